"""Waiting for a `pmsm-bench` child process to be well into its run, on a condition rather than a fixed time."""

from __future__ import annotations

import re
import subprocess
import threading
import time

#: the run's progress line (hil.session.progress): "  t =   1.23 / 600.00 s …"
PROGRESS = re.compile(r"t =\s*([0-9.]+) /")


class StderrLines:
    """The lines a child writes to its stderr (a PIPE), collected by a thread as they come."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.lines: list[str] = []
        self._thread = threading.Thread(target=lambda: self.lines.extend(proc.stderr), daemon=True)
        self._thread.start()

    def text(self) -> str:
        self._thread.join(30)
        return "".join(self.lines)


def wait_for_progress(proc: subprocess.Popen, err: StderrLines, min_t_s: float = 0.0, timeout_s: float = 300.0) -> float:
    """Until the run's progress line shows bench time ≥ `min_t_s` (the first line comes 2 s after the start);
    the time shown. Fails when the process ends first or `timeout_s` passes."""
    deadline = time.monotonic() + timeout_s
    while True:
        shown = [float(m.group(1)) for line in list(err.lines) for m in [PROGRESS.search(line)] if m]
        if shown and shown[-1] >= min_t_s:
            return shown[-1]
        assert proc.poll() is None, f"the run ended before t = {min_t_s} s: {''.join(err.lines)[-2000:]}"
        assert time.monotonic() < deadline, f"no progress to t = {min_t_s} s in {timeout_s} s: {err.lines[-5:]}"
        time.sleep(0.02)


def wait_for_line(proc: subprocess.Popen, err: StderrLines, text: str, timeout_s: float = 300.0) -> None:
    """Until the child's stderr has a line containing `text` (e.g. a daemon's start line, printed once its
    signal handlers are in place). Fails when the process ends first or `timeout_s` passes."""
    deadline = time.monotonic() + timeout_s
    while not any(text in line for line in list(err.lines)):
        assert proc.poll() is None, f"ended before printing {text!r}: {''.join(err.lines)[-2000:]}"
        assert time.monotonic() < deadline, f"no {text!r} in {timeout_s} s: {err.lines[-5:]}"
        time.sleep(0.02)
