"""Recording off the loop: shared-memory rings, the recorder process, and a recorder process killed mid-run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import can
import numpy as np
import pytest

from hil.errors import BenchError
from hil.telemetry import signals as sig
from hil.telemetry.recorder_client import RecorderProcess, _MessageChannel
from hil.telemetry.recorder_process import _messages
from hil.telemetry.recording import read_rrd
from hil.telemetry.shm_ring import MESSAGE_BYTES, PLANT_ROW, SEQUENCE, Ring
from hil.telemetry.sink import SinkSpec
from plant_emulator.params import default_pmsm
from tests.hil.commands.test_can_log import assert_counts_match_the_report

ROOT = Path(__file__).resolve().parents[3]
WIDTH = len(sig.CONTROLLER + sig.OBSERVER)


def test_a_record_is_committed_by_its_sequence_number_and_the_ring_wraps():
    ring = Ring.create(PLANT_ROW.size, 4)
    reader = ring  # the consumer's calls (Ring.attach is for another process: it hands the segment to its owner)
    try:
        assert reader.written(0) == 0
        for i in range(6):
            if i >= 4:
                reader.set_consumed(i - 3)
            PLANT_ROW.pack_into(ring.buf, ring.offset(i), i * 1e-3, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, i + 1)
        assert reader.written(2) == 6 and not reader.committed(6)
        assert PLANT_ROW.unpack_from(reader.buf, reader.offset(5))[0] == pytest.approx(5e-3)
        reader.set_counter("shipped", 6)
        assert ring.counter("shipped") == 6 and not ring.closing()
        ring.set_closing()
        assert reader.closing()
    finally:
        ring.close()
    with pytest.raises(ValueError, match="power-of-two"):
        Ring.create(PLANT_ROW.size, 3)


def _record(process: RecorderProcess, n: int, *, kill_at: int | None = None, period_s: float = 1e-3) -> list[float]:
    """n paced ticks of controller rows, plant rows and frames; the recorder process SIGKILLed at the first tick
    from `kill_at` on at which it has confirmed shipping rows (`process.killed_at`: that tick).
    Returns the µs each record_controller call took."""
    rec = process.recorders[""]
    took = []
    process.killed_at = None
    t0 = time.perf_counter()
    for k in range(n):
        if (kill_at is not None and process.killed_at is None and k >= kill_at and rec.stats()["rows_shipped"] > 0
                and (process.frame_log is None or process.frame_log.stats()["frames_written"] > 0)):
            os.kill(process.pid, signal.SIGKILL)
            process.killed_at = k
        a = time.perf_counter()
        rec.record_controller(k * 1e-3, (float(k),) * WIDTH, (0.0, 1e-5, 0.0), (k, k, 0, 0, 0.1))
        took.append((time.perf_counter() - a) * 1e6)
        rec.record_plant(k * 1e-3, (float(k), 1.0, 2.0, 3.0, 4.0, float(k)))
        if process.frame_log is not None:
            process.frame_log.add(can.Message(arbitration_id=0x23, data=bytes([k % 256]) * 8, is_extended_id=False,
                                              timestamp=1e9 + k * 1e-3, channel="vcan0"))
        time.sleep(max(0.0, t0 + (k + 1) * period_s - time.perf_counter()))
    return took


def test_the_recorder_process_ships_every_row_event_and_frame(tmp_path):
    with RecorderProcess(SinkSpec("save"), save_path=tmp_path / "recording.rrd",
                         can_log=(tmp_path / "bus.log", "vcan0")) as process:
        assert process.alive() and process.save_path == tmp_path / "recording.rrd" and process.recording_id
        process.recorders[""].log_parameters("nominal", default_pmsm(), default_pmsm())
        process.recorders[""].event(0.0, "RUNNING (test)")
        _record(process, 600)
    stats = process.recorders[""].stats()
    assert stats["recorder"] == "process" and stats["recorder_exit"] is None and stats["lost_from_t_s"] is None
    assert stats["rows_recorded"] == stats["rows_shipped"] == 1200 and stats["rows_dropped"] == 0
    rec = read_rrd(tmp_path / "recording.rrd")
    t_s, omega_m = rec.series["/speed/omega_m"]
    assert np.array_equal(omega_m, np.arange(600.0)) and np.allclose(t_s, np.arange(600) * 1e-3)
    assert rec.series["/bus/frames_tx"][1][-1] == 599 and rec.series["/plant/omega_m"][1].size == 600
    assert rec.events["/events"] == [(0.0, "RUNNING (test)", "INFO")] and "/params/nominal/R_s" in rec.static
    frames = list(can.LogReader(tmp_path / "bus.log"))
    assert len(frames) == 600 == process.frame_log.stats()["frames_rx"]
    assert bytes(frames[-1].data) == bytes([599 % 256]) * 8 and frames[0].channel == "vcan0"


def test_frames_not_written_yet_are_queued_not_dropped_until_the_recorder_process_ends(tmp_path):
    with RecorderProcess(SinkSpec("off"), save_path=tmp_path / "r.rrd", can_log=(tmp_path / "bus.log", "vcan0")) as process:
        for k in range(2000):
            process.frame_log.add(can.Message(arbitration_id=0x23, data=bytes([k % 256]), is_extended_id=False,
                                              timestamp=1e9 + k * 1e-3, channel="vcan0"))
        during = process.frame_log.stats()  # a report judged now (before the log's process ends) sees no loss
        assert during["frames_dropped"] == 0 and during["frames_written"] + during["frames_queued"] <= 2000
        assert during["frames_queued"] > 0 or during["frames_written"] == 2000
    final = process.frame_log.stats()
    assert (final["frames_written"], final["frames_dropped"], final["frames_queued"]) == (2000, 0, 0)


def test_a_report_longer_than_a_message_record_reaches_the_recording_whole(tmp_path):
    document = "# run: **PASS**\n" + "".join(f"| metric_{i} | {i}.5 | A |\n" for i in range(400))  # ≈ 9 kB: 3 records
    assert len(document) > 2 * MESSAGE_BYTES
    scalars = {f"metric_{i}": i + 0.5 for i in range(400)} | {"undefined": float("nan")}
    with RecorderProcess(SinkSpec("save"), save_path=tmp_path / "recording.rrd") as process:
        process.recorders[""].log_report(document, scalars)
        process.recorders[""].event(0.0, "after the report")  # the message after a multi-record one is not lost
    rec = read_rrd(tmp_path / "recording.rrd")
    assert rec.documents["/report/summary"] == document
    assert rec.static["/report/metrics/metric_399"] == 399.5 and np.isnan(rec.static["/report/metrics/undefined"])
    assert rec.events["/events"] == [(0.0, "after the report", "INFO")]


def test_a_message_whose_later_parts_are_not_committed_stays_in_the_ring(tmp_path):
    ring = Ring.create(MESSAGE_BYTES, 8)
    try:
        channel = _MessageChannel(ring)
        channel.send("", "event", (0.0, "x" * (2 * MESSAGE_BYTES), "INFO"))  # 3 records
        applied = []

        class Recorder:
            def event(self, *args):
                applied.append(args)

        # the consumer sees the first two records only: nothing applied, nothing consumed
        SEQUENCE.pack_into(ring.buf, ring.offset(2) + ring.record_size - SEQUENCE.size, 0)
        _messages(ring, {"": Recorder()})
        assert applied == [] and ring.consumed() == 0
        SEQUENCE.pack_into(ring.buf, ring.offset(2) + ring.record_size - SEQUENCE.size, 3)
        _messages(ring, {"": Recorder()})
        assert applied == [(0.0, "x" * (2 * MESSAGE_BYTES), "INFO")] and ring.consumed() == 3
        with pytest.raises(ValueError, match="more than 64 records"):
            channel.send("", "event", (0.0, "x" * (64 * MESSAGE_BYTES), "INFO"))
        channel.send("", "event", (0.0, "z" * (2 * MESSAGE_BYTES), "INFO"))  # 3 records more, not consumed
        channel.send("", "event", (0.0, "y" * (6 * MESSAGE_BYTES), "INFO"))  # 7 records, 5 free: dropped whole
        assert channel.dropped == 1
        _messages(ring, {"": Recorder()})
        assert applied[-1] == (0.0, "z" * (2 * MESSAGE_BYTES), "INFO") and ring.consumed() == 6
    finally:
        ring.close()


def test_a_recorder_killed_mid_run_never_stops_the_loop_and_says_from_when_it_lost(tmp_path):
    process = RecorderProcess(SinkSpec("save"), save_path=tmp_path / "recording.rrd",
                              can_log=(tmp_path / "bus.blf", "can0"))
    took = _record(process, 3000, kill_at=700)  # killed once it has shipped (its batches are 0.5 s apart)
    process.close()
    killed = process.killed_at
    assert killed is not None and killed < 2500, "the recorder process shipped nothing in 2.5 s"
    # never a wait on the dead process: as cheap after the kill as before (a loaded host's hiccup at most)
    assert np.median(took[killed:]) < 50.0 and max(took[killed:]) < 100_000.0
    stats = process.recorders[""].stats()
    assert stats["recorder_exit"] == "killed by signal 9 (SIGKILL)"
    lost = stats["lost_from_t_s"]
    assert lost is not None and 0.0 < lost <= killed * 1e-3 + 1e-9  # the first row of the batch it never finished
    assert stats["rows_recorded"] == 6000 and stats["rows_dropped"] == 6000 - stats["rows_shipped"] > 0
    t_s, _ = read_rrd(tmp_path / "recording.rrd").series["/speed/omega_m"]  # what was shipped before is readable:
    assert np.allclose(t_s, np.arange(t_s.size) * 1e-3) and t_s.size >= round(lost / 1e-3)  # every row before `lost`
    log = process.frame_log.stats()
    assert "SIGKILL" in log["write_error"] and log["frames_dropped"] == 3000 - log["frames_written"]
    assert len(list(can.LogReader(tmp_path / "bus.blf"))) >= log["frames_written"] > 0  # (+ a batch not yet counted)


def test_a_recorder_that_cannot_open_its_sink_says_why(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(BenchError, match="did not start"):
        RecorderProcess(SinkSpec("save", path=blocker / "x.rrd"), save_path=tmp_path / "recording.rrd")


def test_up_with_the_recorder_process_logs_and_records_every_tick(tmp_path, capsys):
    from hil.commands.main import main
    from hil.engine.replay import read_can_log, replay_controller
    from hil.config.scenario import load_scenario

    code = main(["up", "scenarios/speed-step.toml", "--bus", f"virtual:rp-{tmp_path.name}", "--recorder", "process",
                 "--rerun", "save", "--no-progress", "--json", "--out", str(tmp_path / "run"), "--duration", "1.0",
                 "--can-log"])
    report = json.loads(capsys.readouterr().out)
    assert code in (0, 1) and report["telemetry"]["run"]["recorder"] == "process"
    assert report["telemetry"]["run"]["rows_dropped"] == 0 and report["telemetry"]["run"]["recorder_exit"] is None
    assert_counts_match_the_report(tmp_path / "run" / "bus.blf", report)
    assert read_rrd(report["recording"]).series["/speed/omega_m"][0].size == report["ticks"] == 1000
    replayed = replay_controller(read_can_log(tmp_path / "run" / "bus.blf"), load_scenario(ROOT / "scenarios/speed-step.toml"))
    assert replayed.agree and replayed.summary()["bit_exact"]


def _recorder_pid(parent: int, timeout_s: float = 60.0) -> int:
    """The PID of `parent`'s recorder process, once it runs."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        for task in Path(f"/proc/{parent}/task").iterdir():
            for pid in (task / "children").read_text().split():
                if b"hil.telemetry.recorder_process" in Path(f"/proc/{pid}/cmdline").read_bytes():
                    return int(pid)
        time.sleep(0.05)
    raise AssertionError("no recorder process")


def test_real_time_records_from_the_recorder_process_by_default_and_lockstep_from_threads(tmp_path, capsys):
    from hil.commands.main import main

    for mode, recorder in (("realtime", "process"), ("lockstep", "thread")):
        code = main(["up", "scenarios/realtime-10s.toml", "--bus", f"virtual:rp-default-{mode}-{tmp_path.name}",
                     "--mode", mode, "--no-progress", "--json", "--out", str(tmp_path / mode), "--duration", "1.0"])
        report = json.loads(capsys.readouterr().out)
        telemetry = report["telemetry"]["run"]
        assert code in (0, 1) and report["mode"] == mode and telemetry["recorder"] == recorder
        assert telemetry["rows_dropped"] == 0 and telemetry.get("recorder_exit") is None
        assert read_rrd(report["recording"]).series["/speed/omega_m"][0].size == report["ticks"] == 1000


def test_the_recorder_choice_resolves_auto_by_mode_and_refuses_an_unknown_one():
    from hil.session.bench import recorder_for

    assert [recorder_for("auto", m) for m in ("realtime", "lockstep")] == ["process", "thread"]
    assert [recorder_for(c, "realtime") for c in ("thread", "process")] == ["thread", "process"]
    with pytest.raises(ValueError, match="auto, thread, process"):
        recorder_for("fork", "realtime")


def _shipped_rows(rrd: Path) -> int:
    """Controller rows a recording being written holds so far (0 before its first batch)."""
    if not rrd.exists():
        return 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a file still being written has no footer yet
        series = read_rrd(rrd).series.get("/speed/omega_m")
    return 0 if series is None else series[0].size


def test_up_goes_on_when_its_recorder_process_is_killed(tmp_path):
    """The default recorder of a real-time `up` (no --recorder: the recorder process) SIGKILLed mid-run, once its
    CAN log shows it writing (it ships every 0.5 s)."""
    proc = subprocess.Popen([sys.executable, "-m", "hil.commands.main", "up", "scenarios/realtime-10s.toml", "--bus",
                             f"virtual:rp-kill-{tmp_path.name}", "--duration", "8",
                             "--no-progress", "--json", "--out", str(tmp_path / "run"), "--can-log"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    recorder = _recorder_pid(proc.pid)
    log, rrd = tmp_path / "run" / "bus.blf", tmp_path / "run" / "recording.rrd"
    end = time.monotonic() + 60.0
    # the run is on and both its outputs are written: the CAN log, and controller rows shipped to the recording
    # (separate batches: killed between them, nothing of the recording would be readable, lost from t = 0)
    while not (log.exists() and log.stat().st_size > 1000 and _shipped_rows(rrd) > 0) and time.monotonic() < end:
        time.sleep(0.2)
    os.kill(recorder, signal.SIGKILL)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode in (0, 1), err
    report = json.loads(out)
    assert report["ticks"] == 8000 and report["faults"] == []
    telemetry = report["telemetry"]["run"]
    assert telemetry["recorder_exit"] == "killed by signal 9 (SIGKILL)" and 0 < telemetry["lost_from_t_s"] < 8
    assert "recorder process killed by signal 9" in err and "lost from bench time" in err
    t_s, _ = read_rrd(report["recording"]).series["/speed/omega_m"]
    assert np.allclose(t_s, np.arange(t_s.size) * 1e-3) and round(telemetry["lost_from_t_s"] / 1e-3) <= t_s.size < 8000
    assert "SIGKILL" in report["can_log"]["write_error"]


def test_a_row_that_cannot_be_packed_is_counted_and_the_rest_go_on(tmp_path):
    with RecorderProcess(SinkSpec("save"), save_path=tmp_path / "recording.rrd") as process:
        rec = process.recorders[""]
        rec.record_controller(0.0, (1.0,) * WIDTH, (0.0, 0.0, 0.0), (0, 0, 0, 0, 0.0))
        rec.record_controller(0.001, (1.0,) * WIDTH, (0.0, 0.0), (0, 0, 0, 0, 0.0))  # a loop tuple one short
        rec.record_controller(0.002, (1.0,) * WIDTH, (0.0, 0.0, 0.0), (0, 0, 0, 0, 0.0))
    stats = process.recorders[""].stats()
    assert (stats["rows_recorded"], stats["rows_shipped"], stats["rows_dropped"]) == (3, 2, 1)
    assert stats["ship_errors"] == 1 and "pack_into expected" in stats["last_ship_error"]
