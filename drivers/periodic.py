"""One function called on a fixed period by a daemon thread: the writers and shippers that drain what a
control loop queued (drivers.canlog's frame writer, hil.telemetry's row shipper and packer).

    PeriodicThread(name, period_s, work)   starts at once; work() at t0 + n·period_s, n = 1, 2, …
        .stop()                            no call after the one running; waits for it; idempotent

A call that overruns its period moves the grid: the next call starts at once and the one after a full
period later, so a slow write is never followed by a burst of catch-up calls. What is left queued
when `stop()` returns is the owner's to drain (its `close()`), on the owner's thread.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable


class PeriodicThread:
    """`work()` every `period_s` seconds on a daemon thread named `name`, until `stop()` (module docstring)."""

    def __init__(self, name: str, period_s: float, work: Callable[[], object]) -> None:
        if not period_s > 0.0:
            raise ValueError(f"PeriodicThread {name!r}: period_s must be > 0, got {period_s!r}")
        self.period_s = period_s
        self._work = work
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        clock, wait, work, period_s = time.monotonic, self._stop.wait, self._work, self.period_s
        next_s = clock() + period_s
        while not wait(max(0.0, next_s - clock())):
            work()
            next_s = max(next_s + period_s, clock())

    def alive(self) -> bool:
        return self._thread.is_alive()

    def stop(self) -> None:
        """No further call; wait for the running one to return (unless called from the thread itself)."""
        self._stop.set()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join()
