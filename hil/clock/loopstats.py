"""Timing statistics of a fixed-period loop: wake lateness, compute time, missed deadlines, CPU use.

Per tick the loop thread calls `LoopStats.record_tick(lateness_ns, compute_ns)`,
or `record_miss(lateness_ns, n_skipped)` when it gave up on deadlines.  Both
write into preallocated `array` rings and integer counters: no allocation, no
sorting, no locks on the hot path.

- wake lateness  = t_start − t_due of a tick (for a miss: how late the loop was
  when it noticed, so stalls and overruns show in the maximum);
- compute time   = t_end − t_start of a tick that ran;
- deadline misses = ticks skipped; ``overrun_fraction = misses / (run + misses)``;
- CPU fraction   = CPU time of the loop thread / wall time since `begin`.

Readers in other threads call `snapshot()` (O(1): counters and maxima, cheap
enough for every CTRL_STATUS frame) or `summary()` (median, p99, histogram:
sorts the rings while holding the GIL, so call it at exit or rarely).
"""

from __future__ import annotations

import threading
import time
from array import array
from bisect import bisect_right
from dataclasses import asdict, dataclass

#: upper edges [µs] of the lateness histogram bins; a last bin holds everything above
HISTOGRAM_EDGES_US: tuple[float, ...] = (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000)
_HISTOGRAM_EDGES_NS = tuple(int(edge * 1000) for edge in HISTOGRAM_EDGES_US)
DEFAULT_CAPACITY = 1 << 16


def percentile(sorted_values: list[float], q: float) -> float:
    """The q-th percentile (0 ≤ q ≤ 100) of ascending `sorted_values`, linear between ranks
    (x at fractional rank r = q/100·(n−1)); NaN for no values."""
    n = len(sorted_values)
    if n == 0:
        return float("nan")
    rank = q / 100.0 * (n - 1)
    low = int(rank)
    high = min(low + 1, n - 1)
    return sorted_values[low] + (sorted_values[high] - sorted_values[low]) * (rank - low)


def sorted_seconds(samples_ns: list[int]) -> list[float]:
    """Samples in ns → ascending seconds, ready for `percentile`."""
    return [value * 1e-9 for value in sorted(samples_ns)]


@dataclass(frozen=True)
class LoopSnapshot:
    """Live, O(1) view of a loop: counts, worst cases and CPU use."""

    ticks_run: int
    deadline_misses: int
    miss_events: int
    lateness_max_s: float
    compute_max_s: float
    elapsed_s: float
    cpu_fraction: float

    @property
    def overrun_fraction(self) -> float:
        """Missed deadlines / deadlines that came due (0 before the first)."""
        due = self.ticks_run + self.deadline_misses
        return self.deadline_misses / due if due else 0.0


@dataclass(frozen=True)
class LoopSummary(LoopSnapshot):
    """Snapshot plus distribution figures over the last `samples` recorded wake-ups."""

    samples: int
    lateness_p50_s: float
    lateness_p99_s: float
    compute_p50_s: float
    compute_p99_s: float
    #: counts per bin: bin i holds lateness < HISTOGRAM_EDGES_US[i] (and ≥ the edge before); last: ≥ the top edge
    lateness_histogram: tuple[int, ...]

    def to_dict(self) -> dict[str, float | int | list[int] | list[float]]:
        """JSON-ready figures, times in µs."""
        fields = asdict(self)
        result: dict[str, float | int | list[int] | list[float]] = {}
        for name, value in fields.items():
            if name.endswith("_s") and name != "elapsed_s":
                result[name[:-2] + "_us"] = value * 1e6
            elif name == "lateness_histogram":
                result["lateness_histogram_edges_us"] = list(HISTOGRAM_EDGES_US)
                result[name] = list(value)
            else:
                result[name] = value
        result["overrun_fraction"] = self.overrun_fraction
        return result


class LoopStats:
    """Preallocated rings of the last `capacity` wake latenesses and compute times, plus counters."""

    def __init__(self, capacity: int = DEFAULT_CAPACITY) -> None:
        if capacity < 1:
            raise ValueError(f"LoopStats capacity must be ≥ 1, got {capacity}")
        self.capacity = capacity
        self._lateness_ns = array("q", bytes(8 * capacity))
        self._compute_ns = array("q", bytes(8 * capacity))
        self._histogram = array("q", bytes(8 * (len(_HISTOGRAM_EDGES_NS) + 1)))
        self.reset()

    def reset(self) -> None:
        """Forget everything recorded (the rings are reused, not reallocated)."""
        self._n_lateness = 0
        self.ticks_run = 0
        self.deadline_misses = 0
        self.miss_events = 0
        self._lateness_max_ns = 0
        self._compute_max_ns = 0
        for i in range(len(self._histogram)):
            self._histogram[i] = 0
        self._cpu_clock: int | None = None
        self._wall0_ns = self._wall1_ns = 0
        self._cpu0_ns = self._cpu1_ns = 0
        self._running = False

    def begin(self) -> None:
        """Start the wall and CPU clocks; call from the loop thread."""
        self._cpu_clock = None
        if hasattr(time, "pthread_getcpuclockid"):
            self._cpu_clock = time.pthread_getcpuclockid(threading.get_ident())
        self._wall0_ns = time.perf_counter_ns()
        self._cpu0_ns = time.thread_time_ns()
        self._running = True

    def end(self) -> None:
        """Stop the clocks; call from the loop thread."""
        self._cpu1_ns = time.thread_time_ns()
        self._wall1_ns = time.perf_counter_ns()
        self._running = False

    def record_tick(self, lateness_ns: int, compute_ns: int) -> None:
        """A tick ran, starting `lateness_ns` after its deadline and taking `compute_ns`."""
        self._lateness_ns[self._n_lateness % self.capacity] = lateness_ns
        self._n_lateness += 1
        self._compute_ns[self.ticks_run % self.capacity] = compute_ns
        self.ticks_run += 1
        self._histogram[bisect_right(_HISTOGRAM_EDGES_NS, lateness_ns)] += 1
        if lateness_ns > self._lateness_max_ns:
            self._lateness_max_ns = lateness_ns
        if compute_ns > self._compute_max_ns:
            self._compute_max_ns = compute_ns

    def record_miss(self, lateness_ns: int, n_skipped: int) -> None:
        """The loop was `lateness_ns` late for a deadline and skipped `n_skipped` ticks."""
        self._lateness_ns[self._n_lateness % self.capacity] = lateness_ns
        self._n_lateness += 1
        self.deadline_misses += n_skipped
        self.miss_events += 1
        self._histogram[bisect_right(_HISTOGRAM_EDGES_NS, lateness_ns)] += 1
        if lateness_ns > self._lateness_max_ns:
            self._lateness_max_ns = lateness_ns

    def _elapsed_and_cpu_ns(self) -> tuple[int, int]:
        if not self._running:
            return self._wall1_ns - self._wall0_ns, self._cpu1_ns - self._cpu0_ns
        wall_ns = time.perf_counter_ns() - self._wall0_ns
        if self._cpu_clock is None:
            return wall_ns, 0
        try:
            return wall_ns, time.clock_gettime_ns(self._cpu_clock) - self._cpu0_ns
        except OSError:
            return wall_ns, 0

    def snapshot(self) -> LoopSnapshot:
        """Counters, maxima and CPU fraction; safe and cheap from any thread."""
        elapsed_ns, cpu_ns = self._elapsed_and_cpu_ns()
        return LoopSnapshot(
            ticks_run=self.ticks_run,
            deadline_misses=self.deadline_misses,
            miss_events=self.miss_events,
            lateness_max_s=self._lateness_max_ns * 1e-9,
            compute_max_s=self._compute_max_ns * 1e-9,
            elapsed_s=elapsed_ns * 1e-9,
            cpu_fraction=cpu_ns / elapsed_ns if elapsed_ns > 0 else 0.0,
        )

    def lateness_samples_ns(self) -> list[int]:
        """The wake latenesses in the ring [ns], unordered (a copy)."""
        return self._lateness_ns[: min(self._n_lateness, self.capacity)].tolist()

    def compute_samples_ns(self) -> list[int]:
        """The compute times in the ring [ns], unordered (a copy)."""
        return self._compute_ns[: min(self.ticks_run, self.capacity)].tolist()

    def summary(self) -> LoopSummary:
        """Snapshot plus median, p99 and histogram over the rings (sorts them: not for the hot path)."""
        lateness = sorted_seconds(self.lateness_samples_ns())
        compute = sorted_seconds(self.compute_samples_ns())
        snapshot = self.snapshot()
        return LoopSummary(
            **asdict(snapshot),
            samples=len(lateness),
            lateness_p50_s=percentile(lateness, 50.0),
            lateness_p99_s=percentile(lateness, 99.0),
            compute_p50_s=percentile(compute, 50.0),
            compute_p99_s=percentile(compute, 99.0),
            lateness_histogram=tuple(self._histogram),
        )
