"""Every benchmark under bench/ runs with short settings and prints the JSON keys its issue names.

(Speed targets are the benchmarks' business, not the tests': these check they run and report.)
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _bench(script: str, *args: str):
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / script), *args], capture_output=True, text=True,
                          cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


def test_sil_throughput_reports_both_periods_compiled_and_interpreted():
    out = _bench("sil_throughput.py", "--duration", "0.2", "--interpreted-duration", "0.05", "--controller",
                 "cascade-pi")
    rows = out["rows"]
    assert [(row["ts"], row["mode"]) for row in rows] == [(125e-6, "compiled"), (1e-3, "compiled"),
                                                         (125e-6, "python-faces"), (1e-3, "python-faces"),
                                                         (125e-6, "interpreted"), (1e-3, "interpreted")]
    assert all(row["sim_s_per_cpu_s"] > 0 and row["sim_s"] == (0.2 if row["mode"] == "compiled" else 0.05)
               for row in rows)
    assert [row["sil_path"] for row in rows] == ["compiled"] * 2 + ["python"] * 4
    assert set(out["speedup"]) == set(out["loop_speedup"]) == {"cascade-pi@0.000125", "cascade-pi@0.001"}


def test_controller_tick_reports_median():
    out = _bench("controller_tick.py", "--ticks", "500")
    assert out["median_us"] > 0


def test_codec_reports_hot_frames():
    out = _bench("codec.py", "--number", "200")
    for key in ("encode_us", "decode_us"):
        assert {"SENSORS", "VOLTAGE"} <= set(out[key]) and all(v > 0 for v in out[key].values())


def test_bus_load_reports_both_rates():
    out = _bench("bus_load.py")
    assert 0 < out["bus_load_1khz"] <= 0.30 < out["bus_load_10khz"]
    assert out["by_rate"]["1000"]["classic"] == out["bus_load_1khz"]
    assert [out["by_rate"][r]["fd_fits"] for r in ("1000", "2000", "5000", "10000")] == [True, True, True, False]
    wide = _bench("bus_load.py", "--bitrate", "2000000", "--data-bitrate", "8000000")
    assert wide["by_rate"]["10000"]["fd_fits"] and wide["by_rate"]["10000"]["fd"] < out["by_rate"]["10000"]["fd"]


def test_fast_rates_reports_each_rate_and_arm():
    out = _bench("fast_rates.py", "--rates", "2000", "--rounds", "1", "--duration", "0.2", "--arms", "off,fd")
    assert [(r["rate_hz"], r["arm"]) for r in out["runs"]] == [(2000, "off"), (2000, "fd")]
    assert all(r["ticks"] == 400 and r["frames_lost"] == 0 for r in out["runs"])
    summary = out["summary"]["2000"]
    assert summary["fd"]["bus_load_nominal"] < summary["off"]["bus_load_nominal"]
    assert summary["off"]["period_us"] == 500.0 and summary["off"]["compute_p50_us"] > 0


def test_telemetry_cost_reports_on_off_and_drops():
    out = _bench("telemetry_cost.py", "--seconds", "0.5")
    assert {"tick_us_off", "tick_us_on", "rows_dropped"} <= set(out)
    assert out["rows_dropped"] == 0
    assert 0 < out["rows_recorded"] == out["rows_shipped"] < out["ticks"]


def test_campaign_throughput_reports_speedup_and_overhead():
    out = _bench("campaign_throughput.py", "--runs", "4", "--duration", "0.2", "--workers", "2", "--repeat", "1")
    assert out["runs"] == 4 and out["workers"] == 2
    assert out["runs_per_s"] > 0 and out["speedup_vs_serial"] > 0 and out["overhead_fraction"] > -1.0


def test_campaign_cpu_reports_both_paths_and_the_fixed_share():
    out = _bench("campaign_cpu.py", "--every", "500", "--rounds", "1")
    assert out["cells"] == 2004 and out["sample"] == 5
    assert len(out["compiled"]) == len(out["interpreted"]) == 1 and out["ratio"] > 1.0
    assert 0.0 < out["loop_cpu_s_mean"] < out["compiled"][0] and out["campaign_fixed_cpu_s"] > 0.0
    assert 0.0 < out["fixed_fraction"] < 1.0


def test_canlog_cost_reports_frame_cost_and_drops():
    out = _bench("canlog_cost.py", "--seconds", "0.5", "--frames", "1000")
    assert {"frame_us", "write_us", "tick_us_off", "tick_us_on", "lateness_us_on_p99"} <= set(out)
    assert out["frames_dropped"] == 0 and out["frames_logged"] > 0


def test_telemetry_cost_of_the_recorder_process_reports_on_off_and_drops():
    out = _bench("telemetry_cost.py", "--seconds", "0.5", "--recorder", "process")
    assert out["recorder"] == "process" and out["rows_dropped"] == 0
    assert 0 < out["rows_recorded"] == out["rows_shipped"] < out["ticks"]


def test_telemetry_soak_reports_nothing_lost():
    out = _bench("telemetry_soak.py", "--seconds", "1")
    assert out["lost"] is False and out["rows_in_recording"] == out["ticks"] == 1000
    assert out["frames_in_log"] == out["frames_logged"] > 0


def test_realtime_recording_reports_misses_per_arm_and_the_ratio_to_off():
    out = _bench("realtime_recording.py", "--rounds", "1", "--duration", "0.5", "--arms", "off,default")
    assert out["arms"] == ["off", "default"] and [r["recorder"] for r in out["runs"]["default"]] == ["process"]
    assert all(r["ticks"] == 500 for arm in out["runs"].values() for r in arm)
    assert set(out["ratio_to_off"]) == {"off", "default"} and isinstance(out["default_ok"], bool)


def test_bus_path_reports_both_buses_against_the_offline_tick():
    out = _bench("bus_path.py", "--ticks", "300", "--rounds", "1", "--paced", "--profile")
    assert out["ticks"] == 300 and all(x > 0 for key in ("bus_tick_us", "python_can_tick_us", "offline_tick_us",
                                                          "paced_compute_p50_us", "paced_offline_compute_p50_us")
                                       for x in out[key])
    assert out["ratio"] > 0 and out["ratio_paced"] > 0
    assert abs(sum(out["breakdown"].values()) - 1.0) < 0.01 and set(out["breakdown"]) == set(out["breakdown_python_can"])


def test_endurance_of_simulate_reports_its_rss_slope_and_disk():
    out = _bench("endurance.py", "--command", "simulate", "--minutes", "0.2")
    assert out["command"] == "simulate" and out["ticks"] == 12_000 and out["disk_mb"] > 0 and out["rss_peak_mb"] > 0


def test_tune_trial_reports_the_cost_of_a_trial():
    out = _bench("tune_trial.py", "--trials", "1", "--duration", "0.2", "--workers", "1")
    assert out["trials"] == 1 and out["cells_per_trial"] == 79  # campaigns/train.toml
    assert out["cell_cpu_s_per_trial"] > 0 and out["parent_cpu_s_per_trial"] > 0 and out["wall_s_per_trial"] > 0
