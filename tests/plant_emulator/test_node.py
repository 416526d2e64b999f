"""The plant node on python-can's virtual bus: lockstep timing and determinism, watchdog, bad frames, status."""

import errno
import threading
import uuid

import can
import numpy as np
import pytest

from drivers.bus import open_bus
from drivers.e2e import protect
from drivers.protocol import Codec, Command, Fault, Msg, NodeState
from plant_emulator.config import PlantConfig
from plant_emulator.model import PmsmModel
from hil.engine.loops import FixedPeriodTick, run_lockstep
from plant_emulator.node import CONSUMES, NodeCfg, PlantNode
from plant_emulator.trace import PlantTrace
from tests.support.plant_node_helpers import ScriptedController, on_wire, rotating_voltage
from hil.config.plant import plant_config_from_dict

SCENARIO = {"machine": {"deviation": {"R_s": 1.1, "J": 0.9}},
            "load": {"profile": "speed-proportional", "coefficient": 0.01, "torque": 0.5}}


@pytest.fixture
def channel():
    return f"plant-node-{uuid.uuid4().hex}"


@pytest.fixture
def buses(channel):
    codec = Codec(1)
    plant_bus = open_bus(f"virtual:{channel}", receive_ids=[codec.ids[m] for m in CONSUMES])
    ctrl_bus = can.Bus(interface="virtual", channel=channel)
    yield plant_bus, ctrl_bus
    plant_bus.shutdown()
    ctrl_bus.shutdown()


def lockstep_run(plant_bus, ctrl_bus, plant=None, script=rotating_voltage, answer_periods=None, **cfg):
    """Run the plant in lockstep (this thread) against a ScriptedController; returns (node, trace, controller)."""
    trace = PlantTrace()
    node = PlantNode(plant_bus, plant or plant_config_from_dict(SCENARIO), NodeCfg(**cfg), hooks=(trace,))
    with ScriptedController(ctrl_bus, script, answer_periods) as ctrl:
        run_lockstep(node, lambda: False)
        node.stop()
    return node, trace.arrays(), ctrl


def offline(plant: PlantConfig, voltages, ts_s: float):
    """PmsmModel fed u_{k-1} over [t_k, t_k+1] (the bench's one period of delay); rows of the state at t_k.

    Before the first VOLTAGE (period 0) the inverter is in its safe state (pulse inhibit by default)."""
    model = PmsmModel(plant.true_pars, substeps=plant.substeps)
    rows = []
    u_prev = (0.0, 0.0)
    for k, u in enumerate(voltages):
        t = k * ts_s
        tau = plant.load.torque(t, model.omega_m)
        rows.append((t, *u_prev, tau, model.i_d, model.i_q, model.omega_m, model.theta_e))
        if k == 0:
            model.step_off(plant.safe_state, tau, ts_s)
        else:
            model.step(*u_prev, tau, ts_s)
        u_prev = u
    return np.array(rows)


def test_lockstep_trajectory_is_the_offline_model_fed_the_decoded_voltages(buses):
    node, tr, ctrl = lockstep_run(*buses, duration_s=0.3)
    assert node.k == 300 and len(tr["t"]) == 300
    assert node.state_at_stop is NodeState.RUNNING and node.faults == 0
    codec = Codec(1)
    ref = offline(plant_config_from_dict(SCENARIO), [on_wire(codec, *rotating_voltage(k)) for k in range(300)], 1e-3)
    got = np.column_stack([tr[n] for n in ("t", "u_alpha", "u_beta", "tau_load", "i_d", "i_q", "omega_m", "theta_e")])
    np.testing.assert_array_equal(got[:, 1:], ref[:, 1:])  # same floats: same voltages, same integrator
    np.testing.assert_allclose(got[:, 0], ref[:, 0], rtol=0, atol=1e-12)
    assert np.abs(tr["i_q"]).max() > 5.0 and np.abs(tr["omega_m"]).max() > 10.0  # a non-trivial trajectory
    assert node.counters.ok == 300 and node.counters.rejected == 0


def test_lockstep_sensors_carry_the_state_at_t_k(buses):
    node, tr, ctrl = lockstep_run(*buses, duration_s=0.05)
    seqs = [s[0] for s in ctrl.sensors]
    assert seqs == [k % 16 for k in range(50)]
    omega_sent = np.array([s[4] for s in ctrl.sensors])
    lsb = Codec(1).message(Msg.SENSORS).get_signal_by_name("omega_m").scale  # 0.125 rad/s
    np.testing.assert_allclose(omega_sent, tr["omega_m"], atol=lsb / 2 + 1e-9)


def test_two_lockstep_runs_are_bit_identical(channel):
    noisy = {**SCENARIO, "plant": {"sensors": {"current_noise_std": 0.05, "speed_noise_std": 0.2}}}
    runs = []
    for i in range(2):
        ch = f"{channel}-{i}"
        with can.Bus(interface="virtual", channel=ch) as pb, can.Bus(interface="virtual", channel=ch) as cb:
            node, tr, ctrl = lockstep_run(pb, cb, plant_config_from_dict(noisy), duration_s=0.2, frame_loss=0.05, seed=3)
            runs.append((tr, ctrl.sensors, node.frames_lost_injected))
    (a, sa, la), (b, sb, lb) = runs
    for name in a:
        assert a[name].tobytes() == b[name].tobytes(), name
    assert sa == sb
    assert la == lb > 0


def test_injected_frame_loss_holds_the_previous_voltage(buses):
    node, tr, _ = lockstep_run(*buses, duration_s=0.2, frame_loss=0.1, seed=5)
    assert node.frames_lost_injected > 0 and node.counters.lost == node.frames_lost_injected
    held = np.flatnonzero((tr["u_alpha"][1:] == tr["u_alpha"][:-1]) & (tr["u_beta"][1:] == tr["u_beta"][:-1]))
    assert len(held) >= node.frames_lost_injected  # a lost VOLTAGE k leaves u_{k-1} applied over the next period


def test_lockstep_watchdog_zeroes_the_voltage_and_reports_it(buses):
    node, tr, ctrl = lockstep_run(*buses, answer_periods=40, duration_s=0.05, lockstep_timeout_s=0.02)
    state = tr["state"]
    # VOLTAGE 0..39 answered; waiting for VOLTAGE 40 times out -> FAULT before period 40 is integrated
    assert np.all(state[:40] == NodeState.RUNNING)
    assert np.all(state[40:] == NodeState.FAULT)
    assert np.all(tr["u_alpha"][40:] == 0.0) and np.all(tr["u_beta"][40:] == 0.0)
    assert tr["u_alpha"][39] != 0.0
    assert node.faults == Fault.WATCHDOG
    assert node.k == 50  # after the trip the plant coasts one period per timeout
    final = ctrl.page0()[-1]
    assert final["state"] == NodeState.STOPPED and final["faults"] == Fault.WATCHDOG
    assert ctrl.heartbeats[-1]["faults"] == Fault.WATCHDOG
    assert any(h["state"] == NodeState.FAULT for h in ctrl.heartbeats) or node.transitions[-2][1] is NodeState.FAULT


def test_clear_fault_resumes_only_after_the_host_command(buses):
    plant_bus, ctrl_bus = buses
    trace = PlantTrace()
    node = PlantNode(plant_bus, plant_config_from_dict(SCENARIO), NodeCfg(lockstep_timeout_s=0.02), hooks=(trace,))
    stop = threading.Event()
    with ScriptedController(ctrl_bus, lambda k: (20.0, 0.0), answer_periods=20) as ctrl:  # 5.6 A: no trip
        runner = threading.Thread(target=run_lockstep, args=(node, stop.is_set), daemon=True)
        runner.start()
        wait_for(lambda: node.state is NodeState.FAULT)
        ctrl.resume()  # the controller answers again: the plant stays in FAULT at 0 V
        wait_for(lambda: ctrl.answers >= 40)
        assert node.state is NodeState.FAULT and node.u_alpha == 0.0
        ctrl.send_command(Command.CLEAR_FAULT)
        wait_for(lambda: node.u_alpha == 20.0)
        stop.set()
        runner.join(5.0)
    node.stop()
    states = [s for _, s, _ in node.transitions]
    assert states == [NodeState.RUNNING, NodeState.FAULT, NodeState.INIT, NodeState.RUNNING, NodeState.STOPPED]


def wait_for(condition, timeout_s: float = 5.0) -> None:
    event = threading.Event()
    for _ in range(int(timeout_s / 0.005)):
        if condition():
            return
        event.wait(0.005)
    raise AssertionError("condition not met in time")


# ---- bad frames, driven by hand (no threads) ----------------------------------------------------


def frame(fid: int, data: bytes, **kw) -> can.Message:
    return can.Message(arbitration_id=fid, data=data, is_extended_id=kw.pop("is_extended_id", False), **kw)


@pytest.fixture
def node(buses):
    plant_bus, _ = buses
    n = PlantNode(plant_bus, plant_config_from_dict({}), NodeCfg())
    n.sample_and_send()  # SENSORS 0 is out; VOLTAGE must answer seq 0
    return n


def test_bad_frames_are_counted_per_kind_and_never_applied(node):
    ctrl = Codec(1)
    vid = ctrl.ids[Msg.VOLTAGE]
    good = ctrl.encode_voltage(0, 100.0, -50.0, node.codec.voltage_challenges[0])  # counter 0
    bad_crc = bytes([good[0] ^ 0x5A]) + good[1:]
    cases = [
        (frame(vid, good[:5]), "dlc"),
        (frame(vid, bad_crc), "crc"),
        (frame(0x7FF, good), "unknown_id"),
        (frame(vid, good, is_extended_id=True), "unknown_id"),
        (frame(vid, ctrl.encode_voltage(5, 100.0, -50.0, node.codec.voltage_challenges[5])), "seq"),  # answers a period never sent
        (frame(vid, ctrl.encode_voltage(0, 320.0, 0.0, node.codec.voltage_challenges[0])), "range"),  # |u| > u_dc/√3
    ]
    for msg, kind in cases:
        before = node.counters.as_dict()
        assert node.handle(msg) is False, kind
        after = node.counters.as_dict()
        assert after[kind] == before[kind] + 1, kind
        assert sum(after.values()) - after["lost"] == sum(before.values()) - before["lost"] + 1
        node.latch_voltage()
        assert (node.u_alpha, node.u_beta) == (0.0, 0.0) and node.state is NodeState.INIT
    fresh = ctrl.encode_voltage(0, 100.0, -50.0, node.codec.voltage_challenges[0])
    assert node.handle(frame(vid, fresh)) is True
    node.latch_voltage()
    assert (node.u_alpha, node.u_beta) == (100.0, -50.0) and node.state is NodeState.RUNNING
    assert node.handle(frame(vid, fresh)) is False  # the same frame again: repeated counter
    assert node.counters.counter == 1
    assert node.handle(frame(vid, ctrl.encode_voltage(0, 1.0, 1.0, node.codec.voltage_challenges[0]))) is False  # a second answer to seq 0
    assert node.counters.seq == 2
    assert node.counters.ok == 1
    node.latch_voltage()
    assert (node.u_alpha, node.u_beta) == (100.0, -50.0)


@pytest.mark.parametrize("bad", [{"ts_s": 0.0}, {"plant_period_divider": 0}, {"watchdog_periods": 0},
                                 {"lockstep_timeout_s": float("nan")}, {"duration_s": -1.0}, {"frame_loss": 1.0}])
def test_node_cfg_rejects_bad_values(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        NodeCfg(**bad)


def test_error_frames_count_as_bus_errors(node):
    node.handle(can.Message(is_error_frame=True))
    assert node.bus_errors == 1 and node.counters.received == 0


def test_a_bus_that_refuses_reads_latches_bus_and_zero_voltage(node, monkeypatch):
    """What python-can raises on a downed SocketCAN interface: the node stays up, in FAULT with BUS."""
    def down(timeout=None):
        raise can.CanOperationError("Error receiving: Network is down [Error Code 100]")

    monkeypatch.setattr(node.endpoint.bus, "recv", down)
    assert node.read(0.0) is False and node.read(0.001) is False
    assert node.endpoint.rx_errors == 2
    assert node.state is NodeState.FAULT and node.faults == Fault.BUS
    assert (node.u_alpha, node.u_beta) == (0.0, 0.0)


def test_random_frames_never_raise_and_each_counts_once(node):
    rng = np.random.default_rng(7)
    codec = Codec(1)
    ids = list(codec.ids.values())
    n = 10_000
    for _ in range(n):
        fid = int(rng.choice(ids)) if rng.random() < 0.7 else int(rng.integers(0, 0x800))
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8))
        width = codec.crc_bits.get(codec.msg_of_id(fid), 8)
        if len(data) >= width // 8 and rng.random() < 0.5:
            data = protect(fid, data, width=width)
        node.handle(frame(fid, data))
        node.latch_voltage()
        assert abs(complex(node.u_alpha, node.u_beta)) <= node.plant.inverter.u_max + 1e-9
    assert node.counters.received == n


def test_host_commands(node):
    host = Codec(1)

    def command(c):
        node.handle(frame(host.ids[Msg.HOST_COMMAND],
                          host.encode(Msg.HOST_COMMAND, {"command": c, "controller": 0, "omega_m_ref": 0.0})))

    command(Command.DISABLE)
    assert node.state is NodeState.DISABLED
    command(Command.ENABLE)
    assert node.state is NodeState.INIT
    node.trip(Fault.OVERSPEED)
    command(Command.DISABLE)
    assert node.state is NodeState.FAULT  # a fault stays latched through DISABLE
    command(Command.ENABLE)
    assert node.state is NodeState.INIT and node.faults == 0


@pytest.mark.parametrize(("attr", "value", "fault"), [
    ("omega_m", 300.0, Fault.OVERSPEED), ("i_q", 20.0, Fault.OVERCURRENT), ("i_d", float("nan"), Fault.NONFINITE),
])
def test_machine_limits_trip(node, attr, value, fault):
    setattr(node.model, attr, value)
    node.integrate(1e-3)
    assert node.state is NodeState.FAULT and node.faults & fault
    assert (node.u_alpha, node.u_beta) == (0.0, 0.0)


def test_drift_sets_the_machine_data_of_every_period(buses):
    plant_bus, _ = buses
    plant = plant_config_from_dict({"plant": {"drift": {"R_s": {"factor": 1.5, "t_start": 0.002, "t_end": 0.004}}}})
    n = PlantNode(plant_bus, plant, NodeCfg())
    for _ in range(7):
        t = n.model.t
        n.integrate(1e-3)
        assert n.model.pars == plant.pars_at(t)


def test_status_pages_round_robin_with_counters(buses, node):
    _, ctrl_bus = buses
    codec = Codec(1)
    node.counters.crc = 7
    node.plant.tau_load = 3.25
    for i in range(4):
        node.slow.service(i * 0.02)
    pages = {}
    for _ in range(6):
        msg = ctrl_bus.recv(0.5)
        if msg.arbitration_id == codec.ids[Msg.PLANT_STATUS]:
            values = codec.decode(Msg.PLANT_STATUS, msg.data)
            pages[values["page"]] = values
    assert sorted(pages) == [0, 1, 2, 3]
    assert pages[0]["u_dc"] == pytest.approx(540.0) and pages[0]["tau_load"] == pytest.approx(3.25)
    assert pages[0]["state"] == NodeState.INIT and pages[1]["rx_crc"] == 7


# ---- real time, ticked by hand ---------------------------------------------------------------


def realtime_node(plant_bus, divider=1, watchdog_periods=3):
    plant = plant_config_from_dict({"plant": {"plant_period_divider": divider}})
    n = PlantNode(plant_bus, plant, NodeCfg(plant_period_divider=divider, watchdog_periods=watchdog_periods))
    return n, FixedPeriodTick(n)


def answer(ctrl_bus, codec, node, seq, u=(50.0, 0.0)):
    """A VOLTAGE answering SENSORS `seq`, its CRC over that frame's CRC byte (the plant's challenge)."""
    challenge = node.codec.voltage_challenges[seq % 16]
    ctrl_bus.send(frame(codec.ids[Msg.VOLTAGE], codec.encode_voltage(seq, *u, challenge)))


def sensors_seqs(ctrl_bus, codec):
    out = []
    msg = ctrl_bus.recv(0.0)
    while msg is not None:
        if msg.arbitration_id == codec.ids[Msg.SENSORS]:
            out.append(codec.decode_sensors(msg.data)[0])
        msg = ctrl_bus.recv(0.0)
    return out


def test_realtime_newest_voltage_from_the_next_plant_period_and_watchdog(buses):
    plant_bus, ctrl_bus = buses
    codec = Codec(1)
    node, tick = realtime_node(plant_bus, watchdog_periods=3)
    tick(0, 0.0)
    assert sensors_seqs(ctrl_bus, codec) == [0]
    answer(ctrl_bus, codec, node, 0, (10.0, 0.0))
    tick(1, 1e-3)
    assert node.state is NodeState.RUNNING and node.u_alpha == 10.0
    answer(ctrl_bus, codec, node, 0, (99.0, 0.0))  # a second answer to SENSORS 0: rejected
    answer(ctrl_bus, codec, node, 1, (20.0, 0.0))
    tick(2, 2e-3)
    assert node.u_alpha == 20.0 and node.counters.seq == 1
    answer(ctrl_bus, codec, node, 1 - 3 % 16, (5.0, 0.0))  # too old for the window
    for j in (3, 4):
        tick(j, j * 1e-3)
        assert node.state is NodeState.RUNNING
    tick(5, 5e-3)  # third tick in a row without a valid VOLTAGE
    assert node.state is NodeState.FAULT and node.faults == Fault.WATCHDOG and node.u_alpha == 0.0
    assert node.counters.seq == 2


def test_realtime_late_answer_within_the_window_is_applied(buses):
    plant_bus, ctrl_bus = buses
    codec = Codec(1)
    node, tick = realtime_node(plant_bus)
    for j in range(3):
        tick(j, j * 1e-3)
    answer(ctrl_bus, codec, node, 1, (30.0, 0.0))  # answers SENSORS 1 while SENSORS 2 is out: age 1
    tick(3, 3e-3)
    assert node.state is NodeState.RUNNING and node.u_alpha == 30.0


def test_realtime_divider_and_overrun_catch_up(buses):
    plant_bus, ctrl_bus = buses
    codec = Codec(1)
    node, tick = realtime_node(plant_bus, divider=4)
    for j in range(8):
        tick(j, j * 2.5e-4)
    assert sensors_seqs(ctrl_bus, codec) == [0, 1]
    assert node.model.t == pytest.approx(8 * 2.5e-4)
    tick(13, 13 * 2.5e-4)  # the scheduler skipped plant ticks 8..12
    assert node.overruns == 5
    assert node.model.t == pytest.approx(14 * 2.5e-4)
    assert sensors_seqs(ctrl_bus, codec) == []  # tick 13 is no control boundary; 8 and 12 were skipped
    assert node.k == 3
    tick(16, 16 * 2.5e-4)
    assert sensors_seqs(ctrl_bus, codec) == [4]


def test_realtime_run_on_the_scheduler(buses):
    from hil.engine.loops import run_node

    plant_bus, ctrl_bus = buses
    node = PlantNode(plant_bus, plant_config_from_dict({}), NodeCfg(duration_s=0.1))
    with ScriptedController(ctrl_bus, lambda k: (20.0, 0.0)) as ctrl:
        run_node(node, "realtime", threading.Event())
    assert node.k == 100 and node.model.t == pytest.approx(0.1)  # skipped deadlines integrated: sim time = wall time
    # one SENSORS per executed tick, none for a skipped one (counted as frames: two executed ticks 16 periods
    # apart carry the same seq, which `ctrl.sensors` keeps once)
    assert ctrl.sensors_frames + node.overruns == 100
    assert ctrl.sensors_frames >= 10
    assert ctrl.page0()[-1]["state"] == NodeState.STOPPED


def test_a_send_that_meets_a_downed_interface_latches_bus_and_zero_voltage(node, monkeypatch):
    """Linux reports an interface going down once per socket, to whichever call comes first; when the
    SENSORS send takes it, the reads only fall silent, so the refused send must latch BUS itself."""
    def down(msg, timeout=None):
        raise can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN) from OSError(
            errno.ENETDOWN, "Network is down")

    monkeypatch.setattr(node.endpoint.bus, "send", down)
    node.sample_and_send()
    assert node.endpoint.tx_errors >= 1 and node.endpoint.rx_errors == 0
    assert node.state is NodeState.FAULT and node.faults == Fault.BUS
    assert (node.u_alpha, node.u_beta) == (0.0, 0.0)
