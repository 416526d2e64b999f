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


def test_out_that_is_a_symbolic_link_is_refused_and_its_target_untouched(tmp_path):
    # issue #20: symlinks in --out were followed, overwriting their targets
    target = tmp_path / "precious"
    target.mkdir()
    (tmp_path / "link").symlink_to(target)
    with pytest.raises(ConfigError, match="symbolic link"):
        outputs.claim_run_dir(tmp_path / "link", SCENARIO, "x")
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("keep me")
    (out / "report.json").symlink_to(victim)
    with pytest.raises(ConfigError, match="report.json is a symbolic link"):
        outputs.claim_run_dir(out, SCENARIO, "x")
    assert victim.read_text() == "keep me" and list(target.iterdir()) == []


def test_a_full_disk_still_leaves_the_report_in_the_fallback_folder(tmp_path, monkeypatch, capsys):
    import errno
    import json
    import os

    out = tmp_path / "run"
    out.mkdir()
    real_open = os.open

    def full_disk(path, *args, **kw):
        if Path(path).parent == out:
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real_open(path, *args, **kw)

    monkeypatch.setattr(outputs.os, "open", full_disk)
    monkeypatch.setenv("PMSM_BENCH_FALLBACK_DIR", str(tmp_path / "fallback"))
    monkeypatch.setattr(outputs, "STORAGE_ERRORS", [])
    written = outputs.write_report(out, {"verdict": "PASS", "ticks": 4000})
    assert written.parent == tmp_path / "fallback" / "pmsm-bench-reports"
    assert json.loads(written.read_text()) == {"verdict": "PASS", "ticks": 4000}
    err = capsys.readouterr().err
    assert f"storage error: cannot write {out / 'report.json'}: No space left on device" in err
    assert str(written) in err and outputs.STORAGE_ERRORS and not (out / "report.json").exists()
