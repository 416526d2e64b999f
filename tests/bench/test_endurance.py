"""The endurance check CI runs: a short real-time `up` with recording on keeps a flat RSS (bench/endurance.py).

The slope is a least-squares fit of the bench process's RSS against ticks done, so a loaded host that
slows the run changes the number of samples, not the slope.  Before the trace was streamed to disk the
slope was 1.3–2.2 kB per tick; a trace kept in memory even as compact float64 rows (trace and plant
truth) would be ≈ 0.3 kB per tick.  The bound, 0.15 kB per tick, sits well between that and what a
streamed run shows (10 min: 0.0001 kB per tick; the pymalloc arena steps of a 45-s run ≤ 0.04).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_a_real_time_run_with_recording_on_keeps_a_flat_rss(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / "endurance.py"), "--minutes", "0.75", "--warmup", "0.3",
                           "--out", str(tmp_path / "run")], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout)
    assert out["command"] == "up" and out["mode"] == "realtime" and out["recorder"] == "process"
    assert out["ticks"] == 45_000 and len(out["samples"]) >= 10
    assert out["rss_slope_kb_per_tick"] is not None and out["rss_slope_kb_per_tick"] <= 0.15, out["samples"]
    assert out["rows_dropped"] == 0 and out["rows_recorded"] == 2 * out["ticks"]
    assert (tmp_path / "run" / "trace.arrows").stat().st_size > 45_000 * 8 * 20 and out["disk_mb_per_hour"] > 0
