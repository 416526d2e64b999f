"""Open-loop replay of CAN logs (hil.engine.replay and `pmsm-bench replay`): a run's own log agrees bit for
bit, a changed gain or plant is caught at its first divergent tick, host commands and faults are followed."""

from __future__ import annotations

import dataclasses
import json
import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest

from drivers.bus import open_bus
from drivers.protocol import ERROR_LIMIT, Codec, Command, Msg, NodeState
from hil.commands import status
from hil.commands.main import main
from hil.config.scenario import load_scenario
from hil.engine.loops import await_first_sensors, run_lockstep
from hil.engine.controller_node import CONSUMES, ControllerNode
from hil.engine.replay import LoggedFrame, read_can_log, replay_controller, replay_plant
from hil.errors import BenchError
from hil.session.bench import PlantHandle

ROOT = Path(__file__).resolve().parents[3]
SPEED_STEP = ROOT / "scenarios" / "speed-step.toml"


def _up(out: Path, scenario: str, *extra: str) -> dict:
    """`up` in this process with a bare --can-log; its report."""
    main(["up", scenario, "--bus", f"virtual:replay-{out.name}", "--rerun", "off", "--no-progress", "--json",
          "--out", str(out), "--can-log", *extra])
    return json.loads((out / "report.json").read_text())


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("lockstep")
    return out, _up(out, "scenarios/speed-step.toml", "--duration", "1.0")


def _with(tmp_path: Path, name: str, text: str) -> Path:
    """speed-step.toml with `text` added before [criteria]."""
    path = tmp_path / name
    path.write_text(SPEED_STEP.read_text().replace("[criteria]", f"{text}\n\n[criteria]"))
    return path


def test_a_lockstep_log_replays_bit_for_bit_against_its_controller_and_plant(lockstep_run):
    out, report = lockstep_run
    frames = read_can_log(out / "bus.blf")
    scenario = load_scenario(SPEED_STEP)
    controller = replay_controller(frames, scenario)
    assert controller.agree and controller.summary()["bit_exact"]
    assert controller.tick.tolist() == list(range(report["ticks"]))
    assert np.allclose(controller.t_s, np.arange(report["ticks"]) * 1e-3)
    plant = replay_plant(frames, scenario)
    assert plant.agree and plant.summary()["bit_exact"] and len(plant.tick) == report["ticks"]


def test_the_command_agrees_with_exit_0_and_draws_both(lockstep_run, capsys):
    out, _ = lockstep_run
    assert main(["replay", str(out / "bus.blf"), "--json"]) == status.PASSED
    summary = json.loads(capsys.readouterr().out)
    assert summary["agree"] and summary["bit_exact"] and summary["first_divergent"] is None
    assert summary["settings_from"].endswith("report.json") and summary["max_abs_delta"] == {"u_alpha": 0.0, "u_beta": 0.0}
    assert Path(summary["figure"]).stat().st_size > 10_000


def test_one_gain_changed_diverges_at_the_first_tick_it_matters(lockstep_run, tmp_path, capsys):
    out, _ = lockstep_run
    changed = _with(tmp_path, "k1.toml", "[controller.backstepping]\nk1 = 20.0")
    code = main(["replay", str(out / "bus.blf"), "--scenario", str(changed), "--json", "--figure", str(tmp_path / "k1.png")])
    summary = json.loads(capsys.readouterr().out)
    assert code == status.FAILED and not summary["agree"]
    first = summary["first_divergent"]
    result = replay_controller(read_can_log(out / "bus.blf"), load_scenario(changed))
    lsb = np.asarray(result.lsb)
    apart = np.flatnonzero((np.abs(result.replayed - result.logged) > lsb * 1.000001).any(axis=1))
    assert first["tick"] == int(result.tick[apart[0]]) and first["tick"] > 0  # nothing differs before the set-point step
    assert summary["max_abs_delta"]["u_alpha"] > 1.0
    assert (tmp_path / "k1.png").is_file()
    assert main(["replay", str(out / "bus.blf"), "--scenario", str(changed), "--tolerance-lsb", "1e6"]) == status.PASSED


def test_set_changes_one_key_on_top_of_the_runs_scenario(lockstep_run, tmp_path, capsys):
    """--set controller.backstepping.k1=20 diverges where the edited file does; settings_from says so."""
    out, _ = lockstep_run
    changed = _with(tmp_path, "k1.toml", "[controller.backstepping]\nk1 = 20.0")
    main(["replay", str(out / "bus.blf"), "--scenario", str(changed), "--json", "--no-figure"])
    by_file = json.loads(capsys.readouterr().out)
    code = main(["replay", str(out / "bus.blf"), "--set", "controller.backstepping.k1=20.0", "--json", "--no-figure"])
    by_set = json.loads(capsys.readouterr().out)
    assert code == status.FAILED and by_set["first_divergent"] == by_file["first_divergent"]
    assert by_set["settings_from"].endswith("report.json with --set controller.backstepping.k1=20.0")


def test_a_run_made_with_set_replays_with_its_overrides(tmp_path, capsys):
    """The report keeps the run's --set overrides, so its own log agrees bit for bit without repeating them."""
    out = tmp_path / "run"
    report = _up(out, "scenarios/speed-step.toml", "--duration", "1.0", "--set", "controller.backstepping.k1=20.0")
    capsys.readouterr()
    assert report["overrides"] == {"controller.backstepping.k1": 20.0}
    assert main(["replay", str(out / "bus.blf"), "--json", "--no-figure"]) == status.PASSED
    assert json.loads(capsys.readouterr().out)["bit_exact"]


def test_the_plant_replay_catches_a_different_machine(lockstep_run, tmp_path, capsys):
    out, _ = lockstep_run
    assert main(["replay", str(out / "bus.blf"), "--plant", "--no-figure"]) == status.PASSED
    heavier = tmp_path / "heavier.toml"
    heavier.write_text(SPEED_STEP.read_text().replace("J = 1.1", "J = 1.3"))
    assert main(["replay", str(out / "bus.blf"), "--plant", "--scenario", str(heavier), "--json", "--no-figure"]) == status.FAILED
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary["node"] == "plant" and summary["first_divergent"]["tick"] > 0


@pytest.mark.parametrize(("scenario", "extra"), [
    ("scenarios/frame-loss.toml", ("--duration", "1.0")),
    ("scenarios/realtime-10s.toml", ("--duration", "1.0")),
])
def test_frame_loss_and_real_time_logs_replay_bit_for_bit(tmp_path, scenario, extra):
    report = _up(tmp_path / "run", scenario, *extra)
    frames = read_can_log(tmp_path / "run" / "bus.blf")
    sc = load_scenario(ROOT / scenario)
    controller, plant = replay_controller(frames, sc), replay_plant(frames, sc, mode=report["mode"])
    assert controller.agree and controller.summary()["bit_exact"] and len(controller.tick) == report["ticks"]
    assert plant.agree and plant.summary()["bit_exact"]


def test_another_node_id_replays_with_its_node_id(tmp_path, capsys):
    _up(tmp_path / "run", "scenarios/speed-step.toml", "--duration", "0.3", "--node-id", "5")
    log = str(tmp_path / "run" / "bus.blf")
    assert main(["replay", log, "--node-id", "5", "--no-figure"]) == status.PASSED
    assert main(["replay", log, "--no-figure"]) == status.BAD_INPUT
    assert "no SENSORS frames of node 1" in capsys.readouterr().err


def test_host_commands_in_the_log_act_on_the_replayed_controller(tmp_path):
    """A daemon-style run: DISABLED at first, then ENABLE, SET_SPEED, DISABLE and ENABLE from a host, mid-run."""
    scenario = load_scenario(SPEED_STEP)
    scenario = dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration_s=0.6))
    spec = f"virtual:replay-host-{tmp_path.name}"
    codec = Codec(1)
    bus = open_bus(spec, receive_ids=[codec.ids[m] for m in CONSUMES], log_path=tmp_path / "daemon.log")
    node = ControllerNode(bus, codec, scenario)
    plant = PlantHandle(scenario, spec, True, 1)
    node.plant_alive = plant.alive
    host, host_codec = can.Bus(interface="virtual", channel=spec.split(":", 1)[1]), Codec(1)

    def command(cmd: Command, **values) -> None:
        signals = {"command": int(cmd), "controller": 0, "omega_m_ref": 0.0, **values}
        host.send(can.Message(arbitration_id=codec.ids[Msg.HOST_COMMAND], data=host_codec.encode(Msg.HOST_COMMAND, signals),
                              is_extended_id=False))

    def steer() -> None:
        for when, cmd, values in ((lambda: node.k >= 40, Command.ENABLE, {}),
                                  (lambda: node.rows >= 150, Command.SET_SPEED, {"omega_m_ref": 50.0}),
                                  (lambda: node.rows >= 300, Command.DISABLE, {}),
                                  (lambda: node.k >= node.k0 + 340, Command.ENABLE, {})):
            while not when() and not node.done():
                time.sleep(0.001)
            command(cmd, **values)

    steering = threading.Thread(target=steer, daemon=True)
    try:
        await_first_sensors(node, 30.0)
        steering.start()
        run_lockstep(node, node.stop_event.is_set)
    finally:
        steering.join(10.0)
        node.shutdown()
        plant.stop()
        bus.shutdown()
        host.shutdown()
    frames = read_can_log(tmp_path / "daemon.log")
    assert sum(f.msg is Msg.HOST_COMMAND for f in frames) == 4
    result = replay_controller(frames, scenario)
    assert result.agree and result.summary()["bit_exact"], result.summary()
    assert "started DISABLED" in result.notes[0]
    assert np.count_nonzero(result.logged.any(axis=1)) > 300  # it did run
    assert (result.tick < 0).sum() >= 40  # the zero answers while DISABLED, before its clock started


def test_a_controller_fault_in_the_log_is_the_replayed_nodes_own(tmp_path, capsys):
    """k1 = 1e12 trips NONFINITE mid-run; the node's immediate FAULT heartbeat is logged ahead of that
    tick's zero answer, yet the replayed node trips there by itself (its own reason in the notes), and
    the same log against the shipped gains diverges before it."""
    out = tmp_path / "run"
    report = _up(out, "scenarios/speed-step.toml", "--duration", "0.5", "--set", "controller.backstepping.k1=1e12")
    capsys.readouterr()
    assert report["state"] == "FAULT" and "is not finite" in report["faults"][0]
    assert main(["replay", str(out / "bus.blf"), "--json", "--no-figure"]) == status.PASSED
    summary = json.loads(capsys.readouterr().out)
    assert summary["bit_exact"] and summary["rows_compared"] == summary["rows"]
    assert report["faults"][0] in summary["notes"]  # "t=… s: controller fault: … is not finite …", the node's words
    assert not any("reports FAULT" in note for note in summary["notes"])
    assert main(["replay", str(out / "bus.blf"), "--scenario", str(SPEED_STEP), "--json", "--no-figure"]) == status.FAILED
    assert json.loads(capsys.readouterr().out)["first_divergent"]["tick"] < report["ticks"]  # the trip's row

def _zeroed_after(frames: list[LoggedFrame], tick: int, report_after: int | None) -> list[LoggedFrame]:
    """The log as if the node had latched a fault the log cannot show at VOLTAGE number `tick`: zero voltage
    from there on, and (unless None) a CTRL_STATUS reporting FAULT `report_after` answers later."""
    codec = Codec(1)
    out, answers = [], 0
    for f in frames:
        if f.msg is Msg.SENSORS:
            codec.keep_challenge(f.data)  # what the logged answers' CRC covers
        if f.msg is Msg.VOLTAGE:
            seq_echo, _, _, _ = codec.decode_voltage(f.data)
            if answers >= tick:
                f = dataclasses.replace(f, data=codec.encode_voltage(seq_echo, 0.0, 0.0,
                                                                     codec.voltage_challenges[seq_echo]))
            answers += 1
            out.append(f)
            if report_after is not None and answers == tick + report_after:
                values = {"state": int(NodeState.FAULT), "faults": 1, "deadline_misses": 0, "worst_lateness": 0.0}
                out.append(LoggedFrame(Msg.CTRL_STATUS, codec.encode_page(Msg.CTRL_STATUS, 0, values), f.timestamp_s))
        elif f.msg is not Msg.CTRL_STATUS and f.msg is not Msg.HEARTBEAT_CTRL or answers < tick:
            out.append(f)
    return out


def test_a_fault_the_log_cannot_explain_ends_the_comparison_at_the_nodes_report(lockstep_run):
    out, _ = lockstep_run
    frames = read_can_log(out / "bus.blf")
    scenario = load_scenario(SPEED_STEP)
    reported = replay_controller(_zeroed_after(frames, 500, 7), scenario)
    assert reported.agree, reported.summary()
    assert reported.summary()["rows_compared"] == len(reported.tick) - 7  # the zero answers before the report
    assert any("reports FAULT" in note for note in reported.notes)
    unreported = replay_controller(_zeroed_after(frames, 500, None), scenario)
    assert unreported.summary()["first_divergent"]["tick"] == 500


def test_bad_input_exits_2_saying_what_to_do(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none.blf")]) == status.BAD_INPUT
    assert "no such CAN log" in capsys.readouterr().err
    garbage = tmp_path / "garbage.blf"
    garbage.write_bytes(b"not a blf file at all" * 10)
    assert main(["replay", str(garbage), "--scenario", str(SPEED_STEP)]) == status.BAD_INPUT
    assert "cannot read it as a CAN log" in capsys.readouterr().err
    alone = tmp_path / "alone.log"
    with can.Logger(alone) as log:
        log(can.Message(arbitration_id=Codec(1).ids[Msg.SENSORS], data=Codec(1).encode_sensors(0, 0, 0, 0, 0),
                        is_extended_id=False, timestamp=1.0))
    assert main(["replay", str(alone)]) == status.BAD_INPUT
    assert "--scenario" in capsys.readouterr().err
    assert main(["replay", str(alone), "--scenario", str(SPEED_STEP)]) == status.BAD_INPUT
    assert "no VOLTAGE frame answering" in capsys.readouterr().err


def test_read_can_log_refuses_a_log_without_bench_frames(tmp_path):
    path = tmp_path / "other.asc"
    with can.Logger(path) as log:
        log(can.Message(arbitration_id=0x7FF, data=b"\x00", is_extended_id=False, timestamp=1.0))
    with pytest.raises(BenchError, match="no SENSORS frames"):
        read_can_log(path)


def _cut_copy(out: Path, dest: Path, keep: float, report_changes: dict | None = None) -> Path:
    """The run folder `out` copied to `dest` with its log cut to the first `keep` of its frames."""
    dest.mkdir()
    report = json.loads((out / "report.json").read_text())
    report.update(report_changes or {})
    (dest / "report.json").write_text(json.dumps(report))
    messages = list(can.LogReader(str(out / "bus.blf")))
    with can.Logger(str(dest / "bus.asc")) as writer:
        for msg in messages[:int(len(messages) * keep)]:
            writer.on_message_received(msg)
    return dest / "bus.asc"


def test_a_truncated_log_does_not_replay_as_agree(lockstep_run, tmp_path, capsys):
    # issue #20: a truncated log replayed as AGREE with no warning
    out, report = lockstep_run
    log = _cut_copy(out, tmp_path / "cut", keep=0.5)
    assert main(["replay", str(log), "--json", "--no-figure"]) == status.FAILED
    summary = json.loads(capsys.readouterr().out)
    assert summary["agree"]  # what the log holds still agrees ...
    assert any(f"the log ends early: it holds {summary['rows']} of the run's {report['ticks']} ticks" in reason
               for reason in summary["incomplete"])  # ... but it is not the run


def test_the_log_of_a_run_that_lost_log_frames_does_not_replay_as_agree(lockstep_run, tmp_path, capsys):
    # issue #20: a recorder killed mid-run lost 36 128 log frames, and replaying that log said AGREE
    out, report = lockstep_run
    cut = dict(report["can_log"], frames_dropped=36128, write_error="the recorder process was killed by SIGKILL")
    log = _cut_copy(out, tmp_path / "lost", keep=1.0, report_changes={"can_log": cut})
    assert main(["replay", str(log), "--no-figure"]) == status.FAILED
    text = capsys.readouterr().out
    assert "INCOMPLETE" in text and "AGREE" not in text
    assert "36128 frames not logged (the recorder process was killed by SIGKILL)" in text


def test_a_dc_link_log_replays_bit_for_bit_with_its_measured_u_dc(tmp_path):
    """A DC link sagging to 60 % under a 150-rad/s set-point (the controller on its voltage limit): the log holds one
    DC_LINK frame per period, the replayed controller handed them as on the bus answers bit for bit, and without
    them (the nominal u_dc's limit) it diverges."""
    scenario = _with(tmp_path, "dc-link.toml", "[plant.drift]\nu_dc = { factor = 0.6, t_start = 0.0, t_end = 0.05 }")
    settings = {"reference.final": 150.0, "load.torque_after": 0.0}
    report = _up(tmp_path / "run", str(scenario), "--duration", "1.0",
                 *(a for k, v in settings.items() for a in ("--set", f"{k}={v}")))
    frames = read_can_log(tmp_path / "run" / "bus.blf")
    assert sum(f.msg is Msg.DC_LINK for f in frames) >= report["ticks"]
    sc = load_scenario(scenario, settings)
    controller, plant = replay_controller(frames, sc), replay_plant(frames, sc)
    assert controller.agree and controller.summary()["bit_exact"] and len(controller.tick) == report["ticks"]
    assert plant.agree and plant.summary()["bit_exact"]
    assert not replay_controller([f for f in frames if f.msg is not Msg.DC_LINK], sc).agree


def test_a_log_of_two_channels_replays_the_one_named_with_channel(lockstep_run, tmp_path, capsys):
    """A trace of two buses (CANalyzer's CAN 1 and CAN 2), the bench's run on the second and a copy of the first
    half of it on the first: refused without --channel (naming both), each channel read alone with it."""
    out, report = lockstep_run
    dest = tmp_path / "two"
    dest.mkdir()
    for name in ("report.json", "scenario.toml"):
        (dest / name).write_bytes((out / name).read_bytes())
    messages = list(can.LogReader(str(out / "bus.blf")))
    with can.Logger(str(dest / "bus.asc")) as writer:
        for k, msg in enumerate(messages):
            writer.on_message_received(can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                                                   data=msg.data, is_extended_id=False, is_rx=msg.is_rx, channel=1))
            if k < len(messages) // 2:
                writer.on_message_received(can.Message(timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
                                                       data=msg.data, is_extended_id=False, is_rx=msg.is_rx, channel=0))
    log = dest / "bus.asc"
    with pytest.raises(BenchError, match="on channels 0, 1 .*--channel N"):
        read_can_log(log)
    first, second, whole = read_can_log(log, channel=0), read_can_log(log, channel=1), read_can_log(out / "bus.blf")
    assert {f.channel for f in first} == {0} and {f.channel for f in second} == {1}
    assert [f.data for f in second] == [f.data for f in whole] and len(first) < len(whole)
    assert main(["replay", str(log), "--no-figure"]) == status.BAD_INPUT
    assert "--channel N" in capsys.readouterr().err
    assert main(["replay", str(log), "--channel", "1", "--json", "--no-figure"]) == status.PASSED
    summary = json.loads(capsys.readouterr().out)
    assert summary["channel"] == 1 and summary["bit_exact"] and summary["rows_compared"] == report["ticks"]


def test_a_plant_log_with_resent_sensors_and_their_answers_replays_bit_for_bit(lockstep_run, tmp_path):
    """A loaded run's log: the plant sent SENSORS k again (a hand-shake or lost-frame resend) and the controller
    answered every copy (fresh E2E counters). The replayed plant counts the logged repeats as its own re-sends,
    so those answers are duplicates as they were on the bus, not `seq` rejections that latch E2E (a micro-VM log
    with such repeats diverged at tick 521 before)."""
    out, report = lockstep_run
    decoder, encoder, period, copies = Codec(1), Codec(1), 300, 12
    sensors_id, voltage_id = decoder.ids[Msg.SENSORS], decoder.ids[Msg.VOLTAGE]
    rewritten: list[can.Message] = []
    for msg in can.LogReader(str(out / "bus.blf")):
        if msg.arbitration_id == sensors_id:
            decoder.keep_challenge(msg.data)
            encoder.keep_challenge(msg.data)
        if msg.arbitration_id != voltage_id:
            rewritten.append(msg)
            continue
        seq, _, u_alpha, u_beta = decoder.decode_voltage(bytes(msg.data))
        sensors = [m for m in rewritten if m.arbitration_id == sensors_id]
        n = copies + 1 if seq == period % 16 and len(sensors) == period + 1 else 1
        for i in range(n):  # the answer, then (at `period`) SENSORS again and the answer to each copy
            if i:
                rewritten.append(sensors[-1])
            data = encoder.encode_voltage(seq, u_alpha, u_beta, encoder.voltage_challenges[seq])
            rewritten.append(can.Message(timestamp=msg.timestamp, arbitration_id=voltage_id, data=data,
                                         is_extended_id=False, is_rx=False))
    path = tmp_path / "resent.blf"
    with can.Logger(str(path)) as writer:
        for msg in rewritten:
            writer.on_message_received(msg)
    frames = read_can_log(path)
    assert sum(f.msg is Msg.SENSORS for f in frames) == sum(f.msg is Msg.SENSORS for f in read_can_log(out / "bus.blf")) + copies
    plant = replay_plant(frames, load_scenario(SPEED_STEP))
    assert plant.agree and plant.summary()["bit_exact"] and len(plant.tick) == report["ticks"]


def test_a_controller_slow_to_answer_the_first_sensors_frame_runs_and_replays_bit_for_bit(tmp_path):
    """Lockstep with a u_dc sag (DC_LINK before each SENSORS): the controller answers SENSORS 0 only after the plant
    repeated it 2 × ERROR_LIMIT times (its hand-shake; under `tests/busy-beside -n 3` a first answer took 3.5 s), then
    answers every queued repeat too. The plant takes the first answer and counts the rest as its own duplicates (on
    3a3bae8 they were `seq`: E2E at t = 81 ms here, at t = 3 ms in the loaded `up`), and the replayed plant, given the
    logged repeats, agrees bit for bit."""
    scenario = load_scenario(_with(tmp_path, "dc-link.toml",
                                   "[plant.drift]\nu_dc = { factor = 0.6, t_start = 0.0, t_end = 0.05 }"))
    scenario = dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration_s=0.3))
    spec = f"virtual:replay-slow-{tmp_path.name}"
    codec = Codec(1)
    bus = open_bus(spec, receive_ids=[codec.ids[m] for m in CONSUMES], log_path=tmp_path / "slow.log")
    sniffer = can.Bus(interface="virtual", channel=spec.split(":", 1)[1])
    node = ControllerNode(bus, codec, scenario)
    plant = PlantHandle(scenario, spec, True, 1)
    node.plant_alive = plant.alive
    repeats = 2 * ERROR_LIMIT
    try:
        node.enable()
        await_first_sensors(node, 30.0)
        seen = 0
        while seen < repeats + 1:  # the controller is slow: SENSORS 0 and its repeats queue up
            frame = sniffer.recv(5.0)
            assert frame is not None, "the plant stopped repeating SENSORS 0"
            seen += frame.arbitration_id == codec.ids[Msg.SENSORS]
        run_lockstep(node, node.stop_event.is_set)
    finally:
        node.shutdown()
        plant.stop()
        bus.shutdown()
        sniffer.shutdown()
    assert node.fault_log == [] and node.rows == scenario.run.n_ticks
    assert node.plant_rx.get("rx_seq", 0) == 0
    frames = read_can_log(tmp_path / "slow.log")
    sensors_0 = next(f for f in frames if f.msg is Msg.SENSORS)
    assert sum(f.msg is Msg.SENSORS and f.data == sensors_0.data for f in frames) >= repeats + 1
    result = replay_plant(frames, scenario)
    assert result.agree and result.summary()["bit_exact"], result.summary()
