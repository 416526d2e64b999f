"""End to end on the host: `pmsm-bench up` in real time at 1 kHz for 10 s over the virtual bus (the
embedded fallback), its report, and its Rerun recording read back row for row."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.support.running import StderrLines, wait_for_progress
from hil.telemetry import signals as sig
from hil.telemetry.recording import read_rrd

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("up-realtime")
    proc = subprocess.run([sys.executable, "-m", "hil.commands.main", "up", "scenarios/realtime-10s.toml", "--bus",
                           "virtual:up-recording-test", "--json", "--no-progress", "--out", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=300)
    report = json.loads(proc.stdout)
    return proc, report, read_rrd(report["recording"])


def test_realtime_run_has_no_safety_fault_and_reports_its_timing(run):
    proc, report, _ = run
    assert report["mode"] == "realtime" and report["embedded"] is True
    assert "embedded fallback" in proc.stderr or "virtual" in proc.stderr
    assert report["faults"] == [] and report["state"] == "STOPPED"
    assert report["ticks"] == 10_000
    timing = report["timing"]
    assert timing["ticks_run"] + timing["deadline_misses"] >= 10_000
    for key in ("lateness_p50_us", "lateness_p99_us", "lateness_max_us"):
        assert report[key] >= 0.0
    assert report["final_abs_speed_error"] < 0.5
    assert proc.returncode == (0 if report["passed"] else 1)


def test_recording_holds_every_tick_of_every_signal(run):
    _, report, rec = run
    assert report["telemetry"]["run"]["rows_dropped"] == 0
    series = rec.run("")
    controller = [s.name for s in sig.CONTROLLER]
    for name in controller + [s.name for s in sig.LOOP + sig.BUS + sig.PLANT]:
        assert name in series, name
    for name in controller + [s.name for s in sig.LOOP + sig.BUS]:
        t_s, values = series[name]
        assert t_s.size == report["ticks"], name
    t_s, _ = series["omega_m"]
    assert np.allclose(np.diff(t_s), 1e-3)
    assert series["tau_load"][0].size == report["ticks"]  # one plant row per control period


def test_recorded_values_reproduce_the_reported_metrics(run):
    _, report, rec = run
    series = rec.run("")
    err = series["omega_m_meas"][1] - series["omega_m_ref"][1]   # the controller view reads the measurement
    assert np.sqrt(np.mean(err**2)) == pytest.approx(report["rmse_speed"], rel=1e-9)
    est = series["omega_m"][1] - series["omega_m_ref"][1]        # the speed the law used, its estimate
    assert np.sqrt(np.mean(est**2)) == pytest.approx(report["rmse_speed_est"], rel=1e-9)
    assert np.mean(np.abs(err)) == pytest.approx(report["mean_abs_speed_error"], rel=1e-9)
    e1 = np.abs(series["e_1"][1]) / series["w_1"][1]
    assert e1.max() == pytest.approx(report["max_e1_over_w1"], rel=1e-9)
    assert series["u_abs"][1].max() == pytest.approx(report["peak_abs_u"], rel=1e-9)
    assert series["tau_load"][1].max() == pytest.approx(14.0)


def test_the_recording_carries_the_report_its_verdict_bounds_and_metrics(run):
    _, report, rec = run
    summary = rec.documents["/report/summary"]
    assert summary.startswith(f"# backstepping on scenarios/realtime-10s.toml: **{report['verdict']}**")
    for key, bound in report["criteria"].items():  # every bound the run was judged by, with the metric it read
        assert f"| {key} | {bound:.6g} |" in summary, key
    for key in ("rmse_speed", "rmse_speed_vs_sp_true", "load_peak_dev_true", "u_q_limit_cycle_amplitude",
                "peak_i_over_trip_true", "deadline_miss_fraction", "ticks"):
        assert rec.static[f"/report/metrics/{key}"] == pytest.approx(report[key], rel=1e-12), key
    undefined = [k for k, v in report.items() if v is None and f"/report/metrics/{k}" in rec.static]
    assert all(np.isnan(rec.static[f"/report/metrics/{k}"]) for k in undefined)


def test_state_changes_are_text_events(run):
    _, _, rec = run
    texts = [text for events in rec.events.values() for _, text, _ in events]
    assert any(text.startswith("RUNNING") for text in texts), texts


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_run_still_leaves_every_tick_in_its_recording(tmp_path, signum):
    proc = subprocess.Popen([sys.executable, "-m", "hil.commands.main", "up", "scenarios/realtime-10s.toml", "--duration", "600",
                             "--bus", f"virtual:up-interrupted-{signum}", "--json", "--out",
                             str(tmp_path)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = StderrLines(proc)
    try:
        wait_for_progress(proc, lines, min_t_s=0.6)  # well over 500 ticks
        proc.send_signal(signum)
        out = proc.stdout.read()
        proc.wait(60)
        err = lines.text()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signum, err
    report = json.loads(out)
    assert report["ticks"] > 500
    assert report["interrupted"] is True and report["verdict"] == "INTERRUPTED" and report["failures"] == []
    assert report["ticks_planned"] == 600_000 and not report["passed"]
    series = read_rrd(report["recording"]).run("")
    for s in sig.CONTROLLER + sig.LOOP + sig.BUS:
        assert series[s.name][0].size == report["ticks"], s.name
    assert report["telemetry"]["run"]["rows_dropped"] == 0
