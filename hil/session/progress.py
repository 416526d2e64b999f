"""A status line on stderr while a long run goes on: `up`, `controller`, `simulate` and `paper` share it.

The line is `text()` of the caller, printed by a daemon thread FIRST_LINE_AFTER_S after the start and then
once a second (on a terminal it rewrites itself with \\r, otherwise one line each), so a run that ends
sooner prints nothing. The run's own loop only publishes its position (an attribute, a counter): the
thread reads it, the hot path never prints.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Callable

#: a run shorter than this (wall clock) prints no progress line at all
FIRST_LINE_AFTER_S = 2.0
#: one line per this many seconds after the first
UPDATE_PERIOD_S = 1.0


class Progress:
    """`Progress(text, enabled)`, then `close()` (also as a context manager) when the run is over."""

    def __init__(self, text: Callable[[], str], enabled: bool = True) -> None:
        self.text = text
        self.printed = 0
        self._done = threading.Event()
        self._end = "\r" if sys.stderr.isatty() else "\n"
        self._thread = None
        if enabled:
            self._thread = threading.Thread(target=self._loop, name="progress", daemon=True)
            self._thread.start()

    def _loop(self) -> None:
        wait_s = FIRST_LINE_AFTER_S
        while not self._done.wait(wait_s):
            print(self.text(), end=self._end, file=sys.stderr, flush=True)
            self.printed += 1
            wait_s = UPDATE_PERIOD_S

    def close(self) -> None:
        self._done.set()
        if self._thread is not None:
            self._thread.join()
            if self.printed and self._end == "\r":
                print(file=sys.stderr)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
