"""`--can-log` on the host (the embedded virtual bus): every format read back with python-can and decoded with
cantools, frame counts equal to the report's, and the log complete on every way a run ends."""

from __future__ import annotations

import importlib.util
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import cantools
import pytest

from drivers.canlog import read_channel
from drivers.protocol import DBC_PATH
from hil.commands import status
from hil.commands.main import main
from tests.support.can_tools import CAN_LOG_FORMATS
from tests.support.running import StderrLines, wait_for_line, wait_for_progress

ROOT = Path(__file__).resolve().parents[3]
FORMATS = CAN_LOG_FORMATS
QUIET = ["--rerun", "off", "--no-progress", "--json"]
#: what the controller node sends and what it receives (hil.engine.controller_node)
SENT = {"VOLTAGE", "CTRL_STATUS", "HEARTBEAT_CTRL"}
RECEIVED = {"SENSORS", "PLANT_STATUS", "HEARTBEAT_PLANT", "HOST_COMMAND"}


def up(tmp_path, capsys, *extra: str, scenario: str = "scenarios/speed-step.toml") -> tuple[int, dict]:
    code = main(["up", scenario, "--bus", f"virtual:can-log-{tmp_path.name}", *QUIET, "--out", str(tmp_path / "run"),
                 *extra])
    return code, json.loads(capsys.readouterr().out)


def frames_by_kind(path: Path) -> tuple[list[can.Message], dict[str, int]]:
    """The log's frames (can.LogReader) and how many of each message, each decoded by cantools from the DBC."""
    db = cantools.database.load_file(str(DBC_PATH))
    frames = list(can.LogReader(path))
    kinds: dict[str, int] = {}
    for msg in frames:
        db.decode_message(msg.arbitration_id, msg.data)
        name = db.get_message_by_frame_id(msg.arbitration_id).name
        kinds[name] = kinds.get(name, 0) + 1
    return frames, kinds


def sensors_repeats(path: Path) -> int:
    """SENSORS frames in the log that repeat the SENSORS frame before them byte for byte (lockstep resends)."""
    sensors_id = cantools.database.load_file(str(DBC_PATH)).get_message_by_name("SENSORS").frame_id
    payloads = [bytes(m.data) for m in can.LogReader(path) if m.arbitration_id == sensors_id]
    return sum(a == b for a, b in zip(payloads, payloads[1:]))


def assert_counts_match_the_report(path: Path, report: dict, *, directions: bool = True) -> dict[str, int]:
    frames, kinds = frames_by_kind(path)
    received = sum(v for k, v in report["frames"]["controller_rx"].items() if k != "lost")
    sent = report["frames"]["controller_tx"]
    assert len(frames) == received + sent
    assert sum(n for k, n in kinds.items() if k in SENT) == sent
    assert sum(n for k, n in kinds.items() if k in RECEIVED) == received
    if directions:
        assert sum(not m.is_rx for m in frames) == sent
    log = report["can_log"]
    assert (log["frames_rx"], log["frames_tx"], log["frames_dropped"], log["write_error"]) == (received, sent, 0, "")
    return kinds


@pytest.mark.parametrize("suffix", FORMATS)
def test_every_format_holds_every_frame_of_the_embedded_run(tmp_path, capsys, suffix):
    (tmp_path / "run").mkdir()
    path = tmp_path / "run" / f"bus{suffix}"
    code, report = up(tmp_path, capsys, "--can-log", str(path), "--duration", "0.5")
    assert code == status.PASSED or code == status.FAILED
    kinds = assert_counts_match_the_report(path, report, directions=suffix != ".csv")  # CSV has no direction column
    # a plant that waited LOST_FRAME_RESEND_S for an answer (a loaded host) sends SENSORS k again, an exact copy,
    # and the controller answers the copy with the same VOLTAGE: every period once, plus those repeats
    repeats = sensors_repeats(path)
    assert kinds["SENSORS"] - repeats == report["ticks"] == 500
    assert kinds["VOLTAGE"] == report["ticks"] + 1 + repeats  # and the zero voltage at shutdown
    # time runs forwards through the whole log, in every format, and spans the run (no epoch stamps among
    # relative ones: a .asc once held a 1.8e9-s trace)
    stamps = [msg.timestamp for msg in can.LogReader(path)]
    assert all(b >= a for a, b in zip(stamps, stamps[1:]))
    assert 0.0 < stamps[-1] - stamps[0] < 600.0
    assert report["can_log"]["path"] == str(path) and report["can_log"]["channel"] == "virtual0"
    # one channel in every format: python-can's reader of each gives its own form of it (docs/logs.md), the
    # same number 0 (Vector's CAN 1) once read_channel maps it; CSV has none
    assert report["can_log"]["channel_number"] == 0
    read_back = {read_channel(suffix, msg.channel) for msg in can.LogReader(path)}
    assert read_back == ({None} if suffix == ".csv" else {0})
    # replay reads every format, and gives a CSV's frames the run's channel (report.json)
    assert main(["replay", str(path), "--json", "--no-figure"]) == status.PASSED
    summary = json.loads(capsys.readouterr().out)
    assert summary["channel"] == 0 and summary["bit_exact"] and summary["rows_compared"] == 500
    assert main(["replay", str(path), "--channel", "1", "--no-figure"]) == status.BAD_INPUT
    assert "no SENSORS frames of node 1 on channel 1" in capsys.readouterr().err


def test_a_bare_can_log_writes_bus_blf_in_the_run_folder(tmp_path, capsys):
    code, report = up(tmp_path, capsys, "--duration", "0.2", "--can-log")
    assert report["can_log"]["path"] == str(tmp_path / "run" / "bus.blf")
    assert_counts_match_the_report(tmp_path / "run" / "bus.blf", report)


@pytest.mark.parametrize(("value", "words"), [
    ("bus.txt", ["--can-log", "unknown CAN log format"]),
    ("/nonexistent-dir/bus.blf", ["--can-log", "does not exist"]),
])
def test_a_log_it_cannot_write_stops_the_command_before_anything_starts(tmp_path, capsys, value, words):
    code = main(["up", "scenarios/speed-step.toml", "--bus", "virtual:x", *QUIET, "--out", str(tmp_path / "run"),
                 "--can-log", value])
    err = capsys.readouterr().err
    assert code == status.BAD_INPUT
    assert all(w in err for w in words)
    assert not (tmp_path / "run").exists()


def test_mf4_without_asammdf_is_refused_naming_the_package(tmp_path, capsys, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "asammdf" else real(name, *a))
    code = main(["controller", "scenarios/speed-step.toml", "--bus", "virtual:x", "--can-log", str(tmp_path / "b.mf4")])
    assert code == status.BAD_INPUT
    assert "asammdf" in capsys.readouterr().err


def test_sigterm_mid_run_leaves_a_complete_log(tmp_path):
    path = tmp_path / "bus.blf"
    proc = subprocess.Popen([sys.executable, "-m", "hil.commands.main", "up", "scenarios/realtime-10s.toml", "--bus",
                             f"virtual:can-log-term-{tmp_path.name}", "--rerun", "off", "--json",
                             "--out", str(tmp_path / "run"), "--can-log", str(path)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = StderrLines(proc)
    wait_for_progress(proc, lines)  # the run's first progress line: it is on
    proc.send_signal(signal.SIGTERM)
    out = proc.stdout.read()
    proc.wait(60)
    err = lines.text()
    assert proc.returncode == status.interrupted(signal.SIGTERM), err
    report = json.loads(out)
    assert report["interrupted"] and 0 < report["ticks"] < 10_000
    assert_counts_match_the_report(path, report)


class _FailingAfter:
    """The controller's bus: sends fail from frame `n` on (a bus going bad mid-run)."""

    def __init__(self, bus, n: int) -> None:
        self.bus = bus
        self.left = n

    def send(self, msg, timeout=None):
        self.left -= 1
        if self.left < 0:
            raise can.CanOperationError("Transmit buffer full")
        self.bus.send(msg, timeout)

    def __getattr__(self, name):
        return getattr(self.bus, name)


def test_a_bus_that_fails_mid_run_keeps_what_went_through(tmp_path, capsys, monkeypatch):
    import drivers.bus
    from drivers.canlog import LoggedBus

    real_open = drivers.bus.open_bus
    opened = []

    def open_bus(*args, **kwargs):
        bus = real_open(*args, **kwargs)
        if isinstance(bus, LoggedBus) and not opened:  # the controller's: its sends start failing
            opened.append(bus)
            bus._bus_send = _FailingAfter(bus.bus, 300).send
        return bus

    monkeypatch.setattr(drivers.bus, "open_bus", open_bus)
    # the in-process log (--recorder thread, the default of real time before issue 19): open_bus wraps the bus
    code, report = up(tmp_path, capsys, "--can-log", str(tmp_path / "bus.asc"), "--mode", "realtime",
                      "--recorder", "thread", "--duration", "0.6", scenario="scenarios/realtime-10s.toml")
    assert code == status.FAULT
    assert report["frames"]["send_errors"] > 0 and report["frames"]["controller_tx"] == 300
    assert_counts_match_the_report(tmp_path / "bus.asc", report)


def test_an_exception_after_the_run_still_closes_the_log(tmp_path, capsys, monkeypatch):
    from hil.engine import loops

    def boom(node, seconds):
        raise RuntimeError("late failure")

    monkeypatch.setattr(loops, "collect_status", boom)
    with pytest.raises(RuntimeError, match="late failure"):
        main(["up", "scenarios/speed-step.toml", "--bus", f"virtual:can-log-boom-{tmp_path.name}", *QUIET,
              "--duration", "0.3", "--out", str(tmp_path / "run"), "--can-log", str(tmp_path / "bus.blf")])
    frames, kinds = frames_by_kind(tmp_path / "bus.blf")  # BLF's header is written at close
    assert kinds["SENSORS"] == 300 and kinds["VOLTAGE"] == 301


def wait_for_frames(path: Path, n: int, timeout_s: float = 300.0) -> None:
    """Until the text log `path` holds `n` frame lines (the writer writes every 50 ms)."""
    deadline = time.monotonic() + timeout_s
    while not (path.exists() and path.read_text().count("\n") >= n):
        assert time.monotonic() < deadline, f"{path}: fewer than {n} frames after {timeout_s} s"
        time.sleep(0.05)


def test_the_plant_logs_what_it_sends_and_receives(tmp_path):
    path = tmp_path / "plant.log"
    proc = subprocess.Popen([sys.executable, "-m", "hil.commands.main", "plant", "--bus", "virtual:plant-alone",
                             "--json", "--can-log", str(path)], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    lines = StderrLines(proc)
    wait_for_line(proc, lines, "plant: lockstep on virtual:plant-alone")  # printed once its handlers are in place
    wait_for_frames(path, 2)
    proc.send_signal(signal.SIGTERM)
    out = proc.stdout.read()
    proc.wait(60)
    err = lines.text()
    assert proc.returncode == 0, err
    summary = json.loads(out)
    frames, kinds = frames_by_kind(path)
    assert kinds["SENSORS"] >= 2  # the lockstep hand-shake, repeated until a controller answers
    assert {"PLANT_STATUS", "HEARTBEAT_PLANT"} <= kinds.keys()
    assert all(not m.is_rx for m in frames) and len(frames) == summary["can_log"]["frames_tx"]


def test_the_controller_daemon_logs_its_last_frames_on_sigterm(tmp_path):
    path = tmp_path / "daemon.asc"
    proc = subprocess.Popen([sys.executable, "-m", "hil.commands.main", "controller", "scenarios/speed-step.toml",
                             "--bus", "virtual:daemon-alone", "--forever", "--json", "--out", str(tmp_path / "run"),
                             "--can-log", str(path)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = StderrLines(proc)
    wait_for_line(proc, lines, "pmsm-bench controller: backstepping on virtual:daemon-alone")
    proc.send_signal(signal.SIGTERM)
    out = proc.stdout.read()
    proc.wait(60)
    err = lines.text()
    assert proc.returncode == status.PASSED, err
    report = json.loads(out)
    kinds = assert_counts_match_the_report(path, report)
    from drivers.endpoint import page_count
    from drivers.protocol import Codec, Msg

    # no plant: only the zero voltage, then STOPPED with the final counters (every status page) and a heartbeat
    assert kinds == {"VOLTAGE": 1, "CTRL_STATUS": page_count(Codec(1), Msg.CTRL_STATUS), "HEARTBEAT_CTRL": 1}


def test_next_steps_say_when_frames_were_not_logged():
    from hil.commands.up import next_steps

    report = {"verdict": "PASS", "scenario": "s.toml",
              "can_log": {"path": "b.blf", "frames_dropped": 3, "write_error": "OSError: [Errno 28] No space left"}}
    assert "3 frames NOT logged: OSError" in next_steps(report, Path("out"))
