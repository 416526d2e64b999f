"""`up --bus socketcan:vcan0 --can-log …` with the plant emulator as a separate process: the controller
process's log in every format read back and decoded, counts equal to the report's; the log replayed
bit for bit against the controller and the plant; the run exported with the plant's own recording."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from tests.hil.commands.test_can_log import assert_counts_match_the_report
from tests.support.can_tools import CAN_LOG_FORMATS

ROOT = Path(__file__).resolve().parents[2]
CLI = [sys.executable, "-m", "hil.commands.main"]
FORMATS = CAN_LOG_FORMATS

#: vcan tests are marked one way: through the vcan_channel fixture (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("vcan_channel")


@pytest.fixture(scope="module", autouse=True)
def warm_imports():
    """Import what the plant process needs once, before the first run: in a fresh micro-VM the first
    reads of the checkout and of rerun's library over 9p take longer than `up`'s 30-s start-up wait."""
    subprocess.run([sys.executable, "-c", "import hil.commands.plant, hil.commands.up, hil.telemetry.recorder"],
                   cwd=ROOT, check=True, timeout=600)


def _cli(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    return subprocess.run([*CLI, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def _up(out: Path, *extra: str) -> dict:
    proc = _cli("up", "scenarios/speed-step.toml", "--bus", "socketcan:vcan0", "--no-progress", "--json",
                "--out", str(out), *extra)
    assert proc.returncode in (0, 1), proc.stderr
    report = json.loads(proc.stdout)
    assert report["embedded"] is False and report["faults"] == []
    return report


@pytest.mark.parametrize("suffix", FORMATS)
def test_every_format_holds_every_frame_the_controller_sent_and_received(tmp_path, suffix):
    path = tmp_path / f"bus{suffix}"
    report = _up(tmp_path / "run", "--rerun", "off", "--duration", "0.3", "--can-log", str(path))
    kinds = assert_counts_match_the_report(path, report, directions=suffix != ".csv")
    assert kinds["SENSORS"] >= report["ticks"] == 300 and kinds["VOLTAGE"] >= report["ticks"] + 1
    assert report["can_log"]["channel"] == "vcan0"


def test_the_vcan_log_replays_bit_for_bit_and_the_run_exports_with_the_plants_truth(tmp_path):
    out = tmp_path / "run"
    report = _up(out, "--rerun", "save", "--duration", "1.0", "--can-log")
    for plant in ((), ("--plant",)):
        proc = _cli("replay", str(out / "bus.blf"), "--json", *plant)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        summary = json.loads(proc.stdout)
        assert summary["agree"] and summary["bit_exact"] and summary["rows"] == report["ticks"]
    proc = _cli("export", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["sources"] == [str(out / "recording.rrd"), str(out / "plant.rrd")]
    table = pq.read_table(out / "recording.parquet")
    error = table["omega_m_ref"].to_numpy() - table["omega_m"].to_numpy()
    assert np.sqrt(np.nanmean(error ** 2)) == pytest.approx(report["rmse_speed"], rel=1e-9)
    assert np.isfinite(table["omega_m_true"].to_numpy()).sum() >= report["ticks"]
