"""bench/loop_timing.py runs briefly and prints the documented JSON rows."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from hil.clock.scheduler import AUTO_STRATEGY

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "loop_timing.py"
KEYS = {"rate_hz", "strategy", "p50_us", "p99_us", "max_us", "overrun_fraction", "cpu_fraction"}


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True, timeout=120)


def test_short_run_prints_one_row_per_rate_and_strategy() -> None:
    result = _run("--seconds", "0.02")
    assert result.returncode == 0, result.stderr
    rows = json.loads(result.stdout)

    assert {(row["rate_hz"], row["strategy"]) for row in rows} >= {
        (rate, strategy) for rate in (1000.0, 10000.0) for strategy in (AUTO_STRATEGY, "naive")
    }
    for row in rows:
        assert KEYS <= row.keys()
        assert 0.0 <= row["p50_us"] <= row["p99_us"] <= row["max_us"] < 1e6
        assert 0.0 <= row["overrun_fraction"] <= 1.0
        assert 0.0 <= row["cpu_fraction"] <= 1.05
        assert row["chosen"] == (row["strategy"] == AUTO_STRATEGY)
    assert sum(row["chosen"] for row in rows) == 2


def test_bad_seconds_is_refused_naming_the_option() -> None:
    result = _run("--seconds", "-1")
    assert result.returncode == 2
    assert "--seconds" in result.stderr
