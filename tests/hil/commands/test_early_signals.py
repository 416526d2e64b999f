"""SIGINT/SIGTERM at any moment of a command's start give a clean exit (128 + n, no traceback): `main` installs
its handlers before it imports the subcommand's heavy modules (numpy, python-can, cantools, Rerun)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.support.running import StderrLines, wait_for_progress

ROOT = Path(__file__).resolve().parents[3]


def handles(pid: int, signum: int) -> bool:
    """Whether process `pid` has a handler for `signum` (the SigCgt mask of /proc/PID/status)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except FileNotFoundError:
        return False
    caught = next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:"))
    return bool(int(caught, 16) >> (signum - 1) & 1)


def start_up(tmp_path: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hil.commands.main", "up", "scenarios/speed-step.toml",
                             "--bus", f"virtual:early-{tmp_path.name}", "--rerun", "off", "--no-progress", "--json",
                             "--duration", "600", "--out", str(tmp_path / "run"), *extra],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_signal_as_soon_as_main_runs_ends_the_command_cleanly(tmp_path, signum):
    """The signal arrives while the subcommand's modules are still being imported (or just after)."""
    proc = start_up(tmp_path)
    try:
        deadline = time.monotonic() + 120.0
        while not handles(proc.pid, signal.SIGTERM):
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "main never installed its SIGTERM handler"
            time.sleep(0.001)
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err


def test_sigterm_once_the_run_has_begun_leaves_a_report(tmp_path):
    """The run's first progress line (stderr, 2 s after the start) says it has begun."""
    proc = subprocess.Popen([sys.executable, "-m", "hil.commands.main", "up", "scenarios/speed-step.toml",
                             "--bus", f"virtual:begun-{tmp_path.name}", "--rerun", "off", "--json",
                             "--duration", "600", "--out", str(tmp_path / "run")],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = StderrLines(proc)
    try:
        wait_for_progress(proc, lines)
        proc.send_signal(signal.SIGTERM)
        out = proc.stdout.read()
        proc.wait(120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    err = lines.text()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["interrupted"] is True and report["ticks"] > 0 and json.loads(out)["ticks"] == report["ticks"]
