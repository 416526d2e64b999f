"""The C example controller (examples/c-controller), built with the system compiler: its frames are the DBC's
(CRC, counter, scaling, as the bench's codec reads them), its law is the example plug-in's to rounding, and
judged from the plant side (`pmsm-bench judge`) on speed-step it passes. Over SocketCAN: tests/vcan/test_judge_vcan.py."""

from __future__ import annotations

import itertools
import json
import math

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.prefilter import PrefilterPars, SpeedPrefilter
from drivers.protocol import Codec, Command, Msg, Receiver
from hil.commands import status
from hil.commands.main import main
from hil.config.scenario import load_scenario
from plant_emulator.plant import Plant
from tests.support.c_controller import CControllerOnBus, CNode, Machine, build

CODEC = Codec(1)
_channels = itertools.count()


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    return build(tmp_path_factory.mktemp("c-controller"))


def _host(command: Command, omega: float = 0.0) -> can.Message:
    data = CODEC.encode(Msg.HOST_COMMAND, {"command": int(command), "controller": 0, "omega_m_ref": omega})
    return can.Message(arbitration_id=CODEC.ids[Msg.HOST_COMMAND], data=data, is_extended_id=False)


def _sensors(seq: int, i_a: float, i_b: float, theta_e: float, omega_m: float) -> can.Message:
    """SENSORS `seq` as the plant sends it, its CRC kept as the challenge the answer's CRC must cover."""
    data = CODEC.encode_sensors(seq, i_a, i_b, theta_e, omega_m)
    CODEC.keep_challenge(data)
    return can.Message(arbitration_id=CODEC.ids[Msg.SENSORS], data=data, is_extended_id=False)


@settings(deadline=None, max_examples=200)
@given(seq=st.integers(0, 15), i_a=st.floats(-20.0, 20.0), i_b=st.floats(-20.0, 20.0),
       theta_e=st.floats(0.0, 6.28), omega_m=st.floats(-255.0, 255.0), omega_sp=st.floats(-300.0, 300.0))  # wire: ±256 rad/s
def test_every_answer_is_a_valid_voltage_frame_echoing_its_sensors(library, seq, i_a, i_b, theta_e, omega_m, omega_sp):
    node = CNode(library)
    receiver = Receiver(CODEC, (Msg.VOLTAGE,))
    for msg in (_host(Command.SET_SPEED, round(omega_sp, 2)), _host(Command.ENABLE)):
        assert node.receive(msg) == []
    (answer,) = node.receive(_sensors(seq, i_a, i_b, theta_e, omega_m))
    got = receiver.receive(answer.arbitration_id, answer.data)
    assert got is not None, receiver.counters.as_dict()  # CRC, length, range as the bench's codec checks them
    seq_echo, _, u_alpha, u_beta = got[1]
    assert seq_echo == seq and math.hypot(u_alpha, u_beta) <= 540.0 / math.sqrt(3.0) + 0.03


def test_a_frame_with_a_bad_crc_or_length_is_not_answered(library):
    node = CNode(library)
    good = _sensors(3, 1.0, -0.5, 1.0, 10.0)
    bad = bytearray(good.data)
    bad[0] ^= 0x01
    assert node.receive(can.Message(arbitration_id=good.arbitration_id, data=bytes(bad), is_extended_id=False)) == []
    assert node.receive(can.Message(arbitration_id=good.arbitration_id, data=good.data[:7], is_extended_id=False)) == []
    assert len(node.receive(good)) == 1


def test_disabled_it_answers_zero_and_a_repeat_gets_the_same_answer_with_a_fresh_counter(library):
    node = CNode(library)
    receiver = Receiver(CODEC, (Msg.VOLTAGE,))
    first = receiver.receive(*(lambda m: (m.arbitration_id, m.data))(node.receive(_sensors(0, 2.0, 1.0, 0.5, 0.0))[0]))
    assert first[1][2:] == (0.0, 0.0)
    node.receive(_host(Command.ENABLE))
    node.receive(_host(Command.SET_SPEED, 50.0))
    answers = [node.receive(_sensors(1, 2.0, 1.0, 0.5, 0.0))[0] for _ in range(2)]
    a, b = (receiver.receive(m.arbitration_id, m.data) for m in answers)
    assert b is not None and a[1][2:] == b[1][2:] and a[1][2:] != (0.0, 0.0) and a[1][1] != b[1][1]


def test_heartbeat_and_status_say_its_state_and_the_plugin_code(library):
    node = CNode(library)
    receiver = Receiver(CODEC, (Msg.HEARTBEAT_CTRL, Msg.CTRL_STATUS))
    node.receive(_host(Command.ENABLE))
    frames = node.poll(0.0) + node.poll(0.03)
    decoded = [receiver.receive(f.arbitration_id, f.data) for f in frames]
    assert all(d is not None for d in decoded), receiver.counters.as_dict()
    by_msg = {}
    for m, values in decoded:
        by_msg.setdefault(m, []).append(values)
    assert by_msg[Msg.HEARTBEAT_CTRL][0]["state"] == 2
    pages = {v["page"]: v for v in by_msg[Msg.CTRL_STATUS]}
    assert pages[0]["state"] == 2 and pages[4]["controller"] == 2


def test_the_c_law_is_the_example_plug_ins_to_rounding_in_a_closed_loop(library):
    from pmsm_example_law import ActiveDampingPi

    scenario = load_scenario("scenarios/speed-step.toml")
    nominal, ts = scenario.plant.nominal, scenario.run.ts_s
    machine = Machine(*(float(getattr(nominal, n)) for n, _ in Machine._fields_))
    c_node, py = CNode(library, machine=machine), ActiveDampingPi(nominal)
    prefilter = SpeedPrefilter(PrefilterPars(20.0))
    plant = Plant(scenario.plant, 1)
    worst = 0.0
    for k in range(scenario.run.n_ticks):
        i_a, i_b, theta_e, omega_m = plant.measure()
        if k == 0:
            prefilter.reset(omega_m)
        sp = scenario.setpoint.value(k * ts)
        u_py = py.step(i_a, i_b, theta_e, omega_m, *prefilter.step(sp, ts), ts)
        u_c = c_node.law_step(i_a, i_b, theta_e, omega_m, sp)
        worst = max(worst, abs(u_py[0] - u_c[0]), abs(u_py[1] - u_c[1]))
        plant.hold(*u_py)
        plant.advance(ts)
    assert worst < 1e-6  # volts: the same law; libm's sin/cos and the operation order differ by rounding only


def test_judged_on_speed_step_it_passes(library, tmp_path):
    spec = f"virtual:c-judge-{next(_channels)}"
    with CControllerOnBus(library, spec.split(":", 1)[1]):
        code = main(["judge", "scenarios/speed-step.toml", "--bus", spec, "--json", "--out", str(tmp_path / "j")])
    report = json.loads((tmp_path / "j" / "report.json").read_text())
    assert code == status.PASSED and report["verdict"] == "PASS", (report["faults"], report["failures"])
    assert report["ticks"] == 2000 and report["controller_info"]["wire_kind"] == "PLUGIN"
    assert report["frames"]["judge_rx"]["crc"] == 0 and report["final_abs_speed_error_vs_ref_true"] < 0.5
