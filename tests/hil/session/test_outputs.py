"""Run folders: unique per run (claimed atomically), removed when a run fails before writing, --out checked."""

from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest

from hil.errors import ConfigError
from hil.session import outputs

ROOT = Path(__file__).resolve().parents[3]
SCENARIO = SimpleNamespace(path="scenarios/speed-step.toml")


def test_runs_started_together_never_share_a_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(outputs, "RUNS", tmp_path / "runs")
    monkeypatch.setattr(outputs.time, "strftime", lambda _fmt: "20261215-120000")  # all in the same second
    claimed: list[Path] = []
    threads = [threading.Thread(target=lambda: claimed.append(outputs.claim_run_dir(None, SCENARIO, "x")))
               for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(set(claimed)) == 8 and all(p.is_dir() for p in claimed)
    assert sorted(p.name for p in claimed)[0] == "speed-step-x-20261215-120000"


def test_a_run_failing_before_it_writes_leaves_no_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(outputs, "RUNS", tmp_path / "runs")
    with pytest.raises(RuntimeError):
        with outputs.run_dir(None, SCENARIO, "x") as path:
            raise RuntimeError("bus did not open")
    assert not path.exists()
    with pytest.raises(RuntimeError):
        with outputs.run_dir(None, SCENARIO, "x") as path:
            (path / "report.json").write_text("{}")
            raise RuntimeError("late")
    assert (path / "report.json").is_file()  # what a run wrote stays


def test_out_that_cannot_be_created_is_bad_input():
    with pytest.raises(ConfigError, match="--out: cannot create /proc/x"):
        outputs.claim_run_dir("/proc/x", SCENARIO, "x")


def test_a_bus_that_does_not_open_leaves_no_run_folder(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "hil", "up", str(ROOT / "scenarios" / "speed-step.toml"),
                           "--bus", "socketcan:nosuch7", "--rerun", "off"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())
