"""The campaign's progress line on stderr: cells done, rate, ETA and the statuses so far."""

from __future__ import annotations

import sys
import time
from collections import Counter

#: at most one line per this many seconds (and always the last one)
UPDATE_PERIOD_S = 1.0


def _clock(seconds: float) -> str:
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"


class CampaignProgress:
    """`update(status)` per finished cell; a line like
    ``campaign: 37/120 cells (30.8 %)  2.1 cells/s  ETA 0:00:39  ok 30 failed 4 tripped 2 error 1``."""

    def __init__(self, total: int, already_done: int, enabled: bool) -> None:
        self.total = total
        self.done = already_done
        self.enabled = enabled
        self.counts: Counter[str] = Counter()
        self._start = time.monotonic()
        self._ran = 0
        self._last = 0.0
        self._end = "\r" if sys.stderr.isatty() else "\n"

    def update(self, status: str) -> None:
        self.done += 1
        self._ran += 1
        self.counts[status] += 1
        now = time.monotonic()
        if self.enabled and (now - self._last >= UPDATE_PERIOD_S or self.done == self.total):
            self._last = now
            print(self.line(now), end=self._end, file=sys.stderr, flush=True)

    def line(self, now: float) -> str:
        elapsed = max(now - self._start, 1e-9)
        rate = self._ran / elapsed
        eta = (self.total - self.done) / rate if rate > 0 else float("inf")
        counts = "  ".join(f"{s} {self.counts[s]}" for s in ("ok", "failed", "tripped", "error"))
        return (f"campaign: {self.done}/{self.total} cells ({100.0 * self.done / max(self.total, 1):.1f} %)  "
                f"{rate:.2f} cells/s  ETA {_clock(eta) if eta != float('inf') else '?'}  {counts}")

    def close(self) -> None:
        if self.enabled and self._end == "\r" and self._ran:
            print(file=sys.stderr)
