"""`simulate --json` and `up --json` (embedded lockstep) both report the truth metrics, and agree on them
within the wire quantisation (SENSORS carries ω_m in 0.01 rad/s steps, the currents in mA)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from hil.results.truth import TRUTH_KEYS

ROOT = Path(__file__).resolve().parents[3]
SETS = ("--set", "run.duration=1.5", "--set", "load.t_step=0.8")
#: |offline − lockstep| allowed per key: a few quantisation steps of what the wire carries
TOLERANCE = {
    "rmse_speed_vs_ref_true": 0.02, "final_abs_speed_error_vs_ref_true": 0.05, "load_peak_dev_true": 0.1, "speed_ripple_pp_true": 0.1,
    "torque_ripple_std": 0.1, "u_q_ac_rms": 1.0, "u_q_limit_cycle_amplitude": 1.0, "peak_abs_i_true": 0.05,
    "rmse_speed_vs_sp_true": 0.02, "final_abs_speed_error_vs_sp_true": 0.05, "ref_lag_rms": 0.02,
    "load_iae_true": 0.01, "load_residual_true": 0.05, "torque_limit_cycle_amplitude": 0.1,
    "peak_i_over_trip_true": 0.005, "steady_window_s": 0.002,
}


def _json(*argv: str) -> dict:
    proc = subprocess.run([sys.executable, "-m", "hil", *argv], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode in (0, 1), proc.stderr
    return json.loads(proc.stdout)


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    out = tmp_path_factory.mktemp("truth")
    offline = _json("simulate", "scenarios/speed-step.toml", "--json", "--rerun", "off", "--out", str(out / "sil"), *SETS)
    bus = _json("up", "scenarios/speed-step.toml", "--bus", "virtual:truth-report-test", "--json", "--no-progress",
                "--rerun", "off", "--out", str(out / "up"), *SETS)
    return offline, bus


def test_both_reports_carry_every_truth_key(reports):
    for report in reports:
        assert set(TRUTH_KEYS) <= set(report)
        assert report["tripped"] is False
        assert all(report[key] is not None for key in TOLERANCE)


def test_offline_and_lockstep_agree_within_the_wire_quantisation(reports):
    offline, bus = reports
    assert bus["embedded"] is True and bus["mode"] == "lockstep"
    for key, tolerance in TOLERANCE.items():
        assert abs(offline[key] - bus[key]) <= tolerance, (key, offline[key], bus[key])
    assert offline["load_peak_dev_true"] > 1.0  # the load step is seen in both
