"""The plant emulator as a separate process on SocketCAN vcan0 (natively or inside tests/vm/run-in-vcan-vm).

Python in the micro-VM is ~20x slower and a process start costs ~30 s there, so two plant processes
serve all tests: a lockstep session (scripted controller, frames injected with cansend, candump -L
log) and a real-time session (watchdog, SIGTERM). The tests assert on what each session recorded.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest

from drivers.e2e import protect
from drivers.protocol import Codec, Fault, Msg, NodeState, load_database
from hil.config.scenario import load_scenario
from plant_emulator.model import PmsmModel

from tests.support.can_tools import Candump, tool
from tests.support.plant_node_helpers import ScriptedController, on_wire, rotating_voltage

#: vcan tests are marked one way: through the vcan_channel fixture (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("vcan_channel")

ROOT = Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "speed-step.toml"
STARTUP_S = 240.0  # importing the plant in the micro-VM takes ~30 s; leave room for a loaded host
LOCKSTEP_PERIODS = 200
INJECT_AT = (40, 90, 140)  # periods before whose answer bad frames are injected
BAD_U = 300.0  # V: the voltage every injected frame carries; it must never be applied
RT_TS = 0.002  # s: real time at 500 Hz, slow enough for the micro-VM, fast enough for the scenario's gains
RT_ANSWERS = 100
RT_WATCHDOG = 5


def vcan0() -> str:
    """vcan0, up (module-scoped fixtures cannot use the function-scoped vcan_channel fixture)."""
    from drivers.vcan import VcanUnavailable, ensure_vcan

    try:
        ensure_vcan("vcan0")
    except VcanUnavailable as exc:
        pytest.skip(str(exc))
    return "vcan0"


def plant_cmd(channel: str, *args: str) -> list[str]:
    return [sys.executable, "-m", "plant_emulator", "--bus", f"socketcan:{channel}", "--json", *args]


def voltage_bytes(codec: Codec, seq_echo: int, counter: int, u_alpha: float, u_beta: float, challenge: int) -> bytes:
    """A VOLTAGE frame with an explicit rolling counter (cantools encode + E2E CRC-16 over the challenge:
    the CRC of the SENSORS frame it answers)."""
    raw = codec.message(Msg.VOLTAGE).encode({"crc": 0, "counter": counter, "seq_echo": seq_echo % 16,
                                              "u_alpha": u_alpha, "u_beta": u_beta})
    return protect(codec.ids[Msg.VOLTAGE], raw, challenge, width=16, challenge_width=16)


def check_running(proc: subprocess.Popen, deadline: float, what: str) -> None:
    if proc.poll() is not None:
        pytest.fail(f"plant exited {proc.returncode} before {what}: {proc.stderr.read()[-3000:]}")
    assert time.monotonic() < deadline, f"timed out waiting for {what}"


def wait_exit(proc: subprocess.Popen, timeout_s: float) -> dict:
    out, err = proc.communicate(timeout=timeout_s)
    assert proc.returncode == 0, f"plant exited {proc.returncode}: {err[-3000:]}"
    return json.loads(out.strip().splitlines()[-1])


# ---- lockstep session ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lockstep(tmp_path_factory):
    """One lockstep run: the test answers SENSORS k with rotating_voltage(k); before the answers in
    INJECT_AT it injects with cansend a bad-CRC, a wrong-DLC, a repeated-counter and a wrong-seq VOLTAGE."""
    channel = vcan0()
    tmp = tmp_path_factory.mktemp("plant-lockstep")
    trace_path = tmp / "trace.npz"
    cansend = tool("cansend")
    codec = Codec(1)
    vid = codec.ids[Msg.VOLTAGE]
    with can.Bus(interface="socketcan", channel=channel) as bus:
        dump = Candump(channel, bus)
        proc = subprocess.Popen(plant_cmd(channel, "--scenario", str(SCENARIO), "--mode", "lockstep",
                                          "--duration", str(LOCKSTEP_PERIODS * 1e-3), "--lockstep-timeout", "30",
                                          "--trace", str(trace_path)),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        sensors, injected, crc_bytes = [], 0, []
        counter, last_seq = 0, None
        deadline = time.monotonic() + STARTUP_S
        while len(sensors) < LOCKSTEP_PERIODS:
            check_running(proc, deadline, f"{LOCKSTEP_PERIODS} lockstep periods")
            frame = bus.recv(1.0)
            if frame is None or frame.arbitration_id != codec.ids[Msg.SENSORS]:
                continue
            values = codec.decode_sensors(frame.data)
            if values[0] == last_seq:
                continue  # the plant repeating SENSORS 0 before the first answer
            last_seq = values[0]
            k = len(sensors)
            sensors.append(values)
            crc_bytes.append(codec.sensors_challenge(frame.data))
            if k in INJECT_AT:
                good_crc = voltage_bytes(codec, k, counter, BAD_U, 0.0, crc_bytes[k])
                bad = {
                    "crc": bytes([good_crc[0] ^ 0xA5]) + good_crc[1:],
                    "dlc": good_crc[:4],
                    "counter": voltage_bytes(codec, k, (counter - 1) % 16, BAD_U, 0.0, crc_bytes[k]),  # repeats the last one
                }
                for data in bad.values():
                    subprocess.run([cansend, channel, f"{vid:03X}#{data.hex().upper()}"], check=True)
                    injected += 1
                # a fresh counter but the wrong period: consumes `counter`, the answer uses the next one
                wrong_seq = voltage_bytes(codec, k + 5, counter, BAD_U, 0.0, crc_bytes[k + 5 - 16])
                subprocess.run([cansend, channel, f"{vid:03X}#{wrong_seq.hex().upper()}"], check=True)
                injected += 1
                counter = (counter + 1) % 16
            bus.send(can.Message(arbitration_id=vid, data=voltage_bytes(codec, k, counter, *rotating_voltage(k),
                                                                        crc_bytes[k]), is_extended_id=False))
            counter = (counter + 1) % 16
        summary = wait_exit(proc, 120)
        log = dump.stop()  # once every frame of the run is in it
    with np.load(trace_path) as data:
        trace = {name: data[name] for name in data.files}
    return {"summary": summary, "sensors": sensors, "trace": trace, "log": log, "injected": injected}


def test_plant_process_answers_in_lockstep(lockstep):
    summary, trace = lockstep["summary"], lockstep["trace"]
    assert [s[0] for s in lockstep["sensors"]] == [k % 16 for k in range(LOCKSTEP_PERIODS)]
    assert summary["periods"] == LOCKSTEP_PERIODS and len(trace["t"]) == LOCKSTEP_PERIODS
    assert summary["state"] == "RUNNING" and summary["faults"] == []
    assert np.all(trace["state"] == NodeState.RUNNING)


def test_injected_frames_are_counted_and_never_applied(lockstep):
    rx = lockstep["summary"]["rx"]
    n = len(INJECT_AT)
    assert (rx["crc"], rx["dlc"], rx["counter"], rx["seq"]) == (n, n, n, n)
    assert rx["ok"] == LOCKSTEP_PERIODS  # each frame counted once: a wrong-seq frame is "seq", not "ok"
    assert rx["lost"] == 0  # the wrong-seq frames' counters kept the stream continuous
    assert rx["unknown_id"] == 0  # the kernel filter keeps candump's probe frames away
    u_abs = np.hypot(lockstep["trace"]["u_alpha"], lockstep["trace"]["u_beta"])
    assert u_abs.max() < 80.0 < BAD_U


def test_candump_log_decodes_with_the_dbc(lockstep):
    db = load_database()
    by_name: dict[str, list[dict]] = {}
    undecodable = []
    for line in lockstep["log"]:
        _, _, frame = line.split()
        fid_hex, data_hex = frame.split("#")
        fid, data = int(fid_hex, 16), bytes.fromhex(data_hex)
        if fid == 0x7FE:
            continue
        message = db.get_message_by_frame_id(fid)
        try:
            by_name.setdefault(message.name, []).append(message.decode(data, decode_choices=False))
        except Exception:
            undecodable.append((message.name, len(data)))
    assert undecodable == [("VOLTAGE", 4)] * len(INJECT_AT)  # exactly the injected wrong-DLC frames
    sensors = by_name["SENSORS"]  # the plant may repeat SENSORS 0 until the first answer
    fresh = [v for i, v in enumerate(sensors) if i == 0 or v["seq"] != sensors[i - 1]["seq"]]
    assert [v["seq"] for v in fresh] == [k % 16 for k in range(LOCKSTEP_PERIODS)]
    assert [v["omega_m"] for v in fresh] == pytest.approx([s[4] for s in lockstep["sensors"]], abs=1e-9)
    assert len(by_name["VOLTAGE"]) == LOCKSTEP_PERIODS + 3 * len(INJECT_AT)
    status = by_name["PLANT_STATUS"]
    assert [v["page"] for v in status[-4:]] == [0, 1, 2, 3]  # the final status: every page once
    assert status[-4]["state"] == NodeState.STOPPED and status[-4]["faults"] == 0
    assert status[-1]["rx_seq"] == len(INJECT_AT)
    assert by_name["HEARTBEAT_PLANT"][-1]["state"] == NodeState.STOPPED


def test_trajectory_equals_the_offline_model_within_the_protocol_quantisation(lockstep):
    """Bit-identical to PmsmModel fed the decoded (0.02-V) voltages; within the quantisation bound
    of docs/plant-node.md when fed the unquantised script."""
    trace = lockstep["trace"]
    plant = load_scenario(SCENARIO).plant
    pars = plant.true_pars
    codec = Codec(1)
    script = [rotating_voltage(k) for k in range(LOCKSTEP_PERIODS)]

    def offline(voltages):
        model = PmsmModel(pars, substeps=plant.substeps)
        rows, u_prev = [], (0.0, 0.0)
        for k, u in enumerate(voltages):
            rows.append((model.i_d, model.i_q, model.omega_m, model.theta_e))
            model.step(*u_prev, plant.load.torque(k * 1e-3, model.omega_m), 1e-3)
            u_prev = u
        return np.array(rows)

    got = np.column_stack([trace[n] for n in ("i_d", "i_q", "omega_m", "theta_e")])
    np.testing.assert_array_equal(got, offline([on_wire(codec, *u) for u in script]))
    raw = offline(script)
    lsb_u = codec.message(Msg.VOLTAGE).get_signal_by_name("u_alpha").scale
    duration = LOCKSTEP_PERIODS * 1e-3
    di = np.sqrt(2.0) * (lsb_u / 2) / pars.R_s  # |δu_αβ| ≤ √2·q/2 through the stator resistance
    dw = 1.5 * pars.n_p * pars.psi_f * di * duration / pars.J  # torque error integrated over the run
    dth = pars.n_p * dw * duration / 2
    err = np.abs(got - raw).max(axis=0)
    assert err[0] <= di and err[1] <= di
    assert err[2] <= dw and np.abs(np.remainder(got[:, 3] - raw[:, 3] + np.pi, 2 * np.pi) - np.pi).max() <= dth
    assert err[1] > 0.0  # the quantisation is visible: the comparison is not vacuous


# ---- real-time session -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def realtime(tmp_path_factory):
    """Real time at 100 Hz: the test controller answers RT_ANSWERS periods and goes silent; once the
    plant reports WATCHDOG the test sends SIGTERM."""
    channel = vcan0()
    tmp = tmp_path_factory.mktemp("plant-realtime")
    scenario = tmp / "rt.toml"
    scenario.write_text(SCENARIO.read_text().replace("ts = 0.001", f"ts = {RT_TS}").replace('mode = "lockstep"', 'mode = "realtime"'))
    trace_path = tmp / "trace.npz"
    with can.Bus(interface="socketcan", channel=channel) as bus:
        proc = subprocess.Popen(plant_cmd(channel, "--scenario", str(scenario), "--no-rt", "--duration", "600",
                                          "--watchdog-periods", str(RT_WATCHDOG), "--trace", str(trace_path)),
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        with ScriptedController(bus, lambda i: (10.0 + 0.1 * i, 0.0), answer_periods=RT_ANSWERS) as ctrl:
            deadline = time.monotonic() + STARTUP_S
            while not any(p["faults"] & Fault.WATCHDOG for p in ctrl.page0()):
                check_running(proc, deadline, "a WATCHDOG fault in PLANT_STATUS")
                time.sleep(0.05)
            proc.send_signal(signal.SIGTERM)
            summary = wait_exit(proc, 120)
    with np.load(trace_path) as data:
        trace = {name: data[name] for name in data.files}
    return {"summary": summary, "trace": trace, "ctrl": ctrl, "scenario": scenario}


def test_watchdog_zeroes_the_voltage_within_the_configured_periods(realtime):
    trace, summary = realtime["trace"], realtime["summary"]
    u = trace["u_alpha"]
    first_zero = int(np.flatnonzero((trace["state"] == NodeState.FAULT) & (u == 0.0))[0])
    last_u = u[first_zero - 1]  # the last valid answer (each answer's voltage differs: 10 V + 0.1 V·i)
    assert last_u >= 10.0
    applied_from = int(np.flatnonzero(u == last_u)[0])  # the period it took effect
    # RT_WATCHDOG executed periods without a fresh VOLTAGE trip the plant; deadlines a slow guest
    # skipped are integrated afterwards as extra rows (counted in overruns)
    assert RT_WATCHDOG <= first_zero - applied_from <= RT_WATCHDOG + summary["overruns"]
    assert np.all(trace["u_alpha"][first_zero:] == 0.0) and np.all(trace["u_beta"][first_zero:] == 0.0)
    assert summary["faults"] == ["WATCHDOG"] and summary["state"] == "FAULT"
    np.testing.assert_allclose(np.diff(trace["t"]), RT_TS, atol=1e-9)


def test_sigterm_sends_a_final_stopped_status_and_exits_0(realtime):
    ctrl = realtime["ctrl"]
    assert ctrl.page0()[-1]["state"] == NodeState.STOPPED
    assert ctrl.page0()[-1]["faults"] == Fault.WATCHDOG
    assert ctrl.heartbeats[-1]["state"] == NodeState.STOPPED
    assert realtime["summary"]["transitions"][-1]["state"] == "STOPPED"
