"""Fixed-period scheduler: tick k is due at t0 + k·T (absolute deadlines, no drift).

API used by the controller and plant nodes::

    from hil.clock.scheduler import FixedPeriodScheduler

    sched = FixedPeriodScheduler(1e-3, cpu=1)        # strategy="auto", realtime=True
    summary = sched.run(tick, stop=stop_event)       # tick(k: int, t_due_s: float) -> bool | None
    sched.request_stop()                             # any thread or a signal handler; ends run() within a period
    sched.stats.snapshot()                           # any thread, O(1): deadline_misses, lateness_max_s, ...
    sched.rt_report                                  # what SCHED_FIFO / pinning / gc set-up obtained

- `run` calls ``tick(k, t_due_s)`` once per period in the calling thread;
  ``t_due_s`` is the deadline on the `time.perf_counter` clock.  A tick returning
  False ends the run; ``n_ticks`` ends it after deadline ``n_ticks − 1`` (run or
  skipped); ``stop`` (a `threading.Event`) and `request_stop` end it before the
  next tick.  Tick exceptions propagate, with the thread's state restored.
  `run` returns the final `hil.clock.loopstats.LoopSummary`.
- Overruns: a tick runs only if it can start within ``late_tolerance_s``
  (default T/2) of its deadline.  Otherwise (the previous tick ran long, or the
  host stalled the sleep) the loop counts the missed deadlines, skips them and
  waits for the next future deadline — it never bursts to catch up.
- Wake-up strategies: ``sleep-spin`` sleeps (`time.sleep`) until a spin window
  before the deadline and spins on `time.perf_counter_ns` for the rest;
  ``timerfd`` does the same with a Linux timerfd armed at an absolute time
  instead of `time.sleep`; ``naive`` is a plain `time.sleep` to the deadline.
  ``auto`` = `AUTO_STRATEGY`, chosen by measurement (`bench/loop_timing.py`,
  figures in docs/timing.md).
- Spin window: fixed if ``spin_s`` is given (0 = no spin); by default adaptive —
  it tracks the 99.5th percentile of the coarse wake-up's oversleep (online
  quantile estimate, below; stalls longer than T/2 left out) plus a margin, so
  it grows on a loaded machine and shrinks, saving CPU, on a quiet one.
- ``realtime=True`` asks for SCHED_FIFO, pinning to ``cpu`` (if given) and 1 ns
  timer slack; gc is collected, frozen and disabled during the run unless
  ``freeze_gc=False``.  What is not granted is logged (warning, logger
  ``hil.clock.scheduler``) at the first run and kept in `rt_report.notes`; everything
  is restored when `run` returns.
- Spinning never exceeds half a period (``spin_s ≤ T/2``), so the loop always
  sleeps and SCHED_FIFO's RT throttling (95 % per second) is never hit by it.
Lockstep users do not use this clock at all.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from contextlib import nullcontext
from threading import Event

from hil.errors import ConfigError
from hil.clock.loopstats import DEFAULT_CAPACITY, LoopStats, LoopSummary
from hil.clock.rt import (
    RtReport,
    TimerFd,
    check_cpu,
    check_fifo_priority,
    realtime_thread,
    timerfd_unavailable_reason,
)

STRATEGIES = ("auto", "sleep-spin", "timerfd", "naive")
#: the strategy `auto` resolves to: in bench/loop_timing.py it beat naive by 10–75× on p99 at 1 kHz and tied
#: with timerfd (docs/timing.md), which it beats on simplicity and portability
AUTO_STRATEGY = "sleep-spin"
#: initial adaptive spin window, min(this, T/2); on a quiet machine 200 µs kept p99 ≤ 40 µs at ≈ 20 % CPU
DEFAULT_SPIN_S = 200e-6
#: adaptive spin = clamp(q̂ + SPIN_MARGIN_NS, SPIN_MIN_NS, T/2), where q̂ estimates the SPIN_QUANTILE
#: quantile of the oversleep x of the coarse wake-up: q̂ += UP if x > q̂ else −= DOWN, UP/DOWN = q/(1−q)
SPIN_QUANTILE = 0.995
SPIN_DOWN_NS = 100
SPIN_UP_NS = round(SPIN_DOWN_NS * SPIN_QUANTILE / (1 - SPIN_QUANTILE))
SPIN_MARGIN_NS = 10_000
SPIN_MIN_NS = 20_000
PERIOD_RANGE_S = (10e-6, 1.0)
DEFAULT_FIFO_PRIORITY = 50
TIMER_SLACK_NS = 1

Tick = Callable[[int, float], "bool | None"]

_log = logging.getLogger(__name__)


def _never() -> bool:
    return False


class FixedPeriodScheduler:
    """Calls a tick at absolute deadlines t0 + k·T, skipping (and counting) deadlines it cannot meet."""

    def __init__(
        self,
        period_s: float,
        strategy: str = "auto",
        spin_s: float | None = None,
        realtime: bool = True,
        cpu: int | None = None,
        *,
        late_tolerance_s: float | None = None,
        freeze_gc: bool = True,
        fifo_priority: int = DEFAULT_FIFO_PRIORITY,
        stats_capacity: int = DEFAULT_CAPACITY,
    ) -> None:
        low, high = PERIOD_RANGE_S
        if not isinstance(period_s, (int, float)) or not low <= period_s <= high:
            raise ConfigError(
                "scheduler.period_s", f"{period_s!r} s is outside {low:g}..{high:g} s", "tested from 100 µs to 10 ms"
            )
        if strategy not in STRATEGIES:
            raise ConfigError(
                "scheduler.strategy", f"unknown strategy {strategy!r}", f"use one of {', '.join(STRATEGIES)}"
            )
        self.period_s = float(period_s)
        self.strategy = self._resolve_strategy(strategy)
        initial_spin_s = self._check_spin(spin_s)
        tolerance_s = self.period_s / 2 if late_tolerance_s is None else late_tolerance_s
        if not 0.0 < tolerance_s <= self.period_s:
            raise ConfigError(
                "scheduler.late_tolerance_s",
                f"{tolerance_s!r} s is outside (0, T = {self.period_s:g} s]",
                "every real wake-up is a little late, so it must be positive",
            )
        check_cpu(cpu)
        if realtime:
            check_fifo_priority(fifo_priority)
        self.late_tolerance_s = tolerance_s
        self.realtime = realtime
        self.cpu = cpu
        self.freeze_gc = freeze_gc
        self.fifo_priority = fifo_priority
        self.stats = LoopStats(stats_capacity)
        self.rt_report: RtReport | None = None
        self._period_ns = round(self.period_s * 1e9)
        self._tolerance_ns = round(tolerance_s * 1e9)
        self._spin_ns = round(initial_spin_s * 1e9)
        self._spin_max_ns = self._period_ns // 2
        self._adaptive = spin_s is None and self.strategy != "naive"
        self._oversleep_q_ns = self._spin_ns - SPIN_MARGIN_NS
        self._stop_requested = False
        self._coarse_sleep_until_ns: Callable[[int], None] = _sleep_until_ns

    @property
    def spin_s(self) -> float:
        """The spin window now [s] (the adaptive one moves while running)."""
        return self._spin_ns * 1e-9

    @staticmethod
    def _resolve_strategy(strategy: str) -> str:
        if strategy == "auto":
            return AUTO_STRATEGY
        if strategy == "timerfd":
            reason = timerfd_unavailable_reason()
            if reason is not None:
                raise ConfigError("scheduler.strategy", f"timerfd unavailable: {reason}", "use sleep-spin or auto")
        return strategy

    def _check_spin(self, spin_s: float | None) -> float:
        half_period_s = self.period_s / 2
        if spin_s is None:
            return 0.0 if self.strategy == "naive" else min(DEFAULT_SPIN_S, half_period_s)
        if self.strategy == "naive" and spin_s != 0:
            raise ConfigError(
                "scheduler.spin_s", "the naive strategy does not spin", "leave spin_s unset or pick sleep-spin"
            )
        if not 0.0 <= spin_s <= half_period_s:
            raise ConfigError(
                "scheduler.spin_s",
                f"{spin_s!r} s is outside 0..T/2 = {half_period_s:g} s",
                "a longer spin would starve the CPU (and trip RT throttling under SCHED_FIFO)",
            )
        return float(spin_s)

    def request_stop(self) -> None:
        """Ask `run` to return before its next tick; safe from any thread and from signal handlers."""
        self._stop_requested = True

    def run(self, tick: Tick, *, n_ticks: int | None = None, stop: Event | None = None) -> LoopSummary:
        """Call ``tick(k, t_due_s)`` at t0 + k·T (t0 one period from now) until stopped; return the stats summary."""
        if n_ticks is not None and n_ticks < 0:
            raise ConfigError("scheduler.n_ticks", f"{n_ticks} is negative")
        realtime = self.realtime
        with realtime_thread(
            fifo_priority=self.fifo_priority if realtime else None,
            cpu=self.cpu,
            timer_slack_ns=TIMER_SLACK_NS if realtime else None,
            freeze_gc=self.freeze_gc,
        ) as report, (TimerFd() if self.strategy == "timerfd" else nullcontext()) as timer:
            if self.rt_report is None:
                for note in report.notes:
                    _log.warning("scheduler: %s", note)
            self.rt_report = report
            self._coarse_sleep_until_ns = _sleep_until_ns if timer is None else timer.sleep_until_ns
            self.stats.reset()
            self.stats.begin()
            try:
                k_end = sys.maxsize if n_ticks is None else n_ticks
                self._loop(tick, k_end, _never if stop is None else stop.is_set)
            finally:
                self.stats.end()
                self._stop_requested = False
        return self.stats.summary()

    def _loop(self, tick: Tick, k_end: int, stop_is_set: Callable[[], bool]) -> None:
        clock = time.perf_counter_ns
        wait = _sleep_until_ns if self.strategy == "naive" else self._wait_coarse_then_spin
        period_ns = self._period_ns
        tolerance_ns = self._tolerance_ns
        record_tick = self.stats.record_tick
        record_miss = self.stats.record_miss
        t0_ns = clock() + period_ns
        k = 0
        due_ns = t0_ns
        while k < k_end and not self._stop_requested and not stop_is_set():
            wait(due_ns)
            t_start_ns = clock()
            lateness_ns = t_start_ns - due_ns
            if lateness_ns > tolerance_ns:
                k_next = min((t_start_ns - t0_ns) // period_ns + 1, k_end)
                record_miss(lateness_ns, k_next - k)
                k = k_next
                due_ns = t0_ns + k * period_ns
                continue
            go_on = tick(k, due_ns * 1e-9)
            record_tick(lateness_ns, clock() - t_start_ns)
            if go_on is False:
                break
            k += 1
            due_ns += period_ns

    def _wait_coarse_then_spin(self, due_ns: int) -> None:
        """Coarse wait until the spin window before the deadline, then spin on perf_counter_ns until it."""
        clock = time.perf_counter_ns
        wake_ns = due_ns - self._spin_ns
        if wake_ns > clock():
            self._coarse_sleep_until_ns(wake_ns)
            if self._adaptive:
                self._adapt_spin(clock() - wake_ns)
        while clock() < due_ns:
            pass

    def _adapt_spin(self, oversleep_ns: int) -> None:
        """One step of the online quantile estimate of the oversleep; the spin window follows it.

        An oversleep beyond T/2 is a stall no allowed spin could hide: it is left out, so stalls
        do not drive the window (and the CPU spent) to its cap."""
        if oversleep_ns >= self._spin_max_ns:
            return
        if oversleep_ns > self._oversleep_q_ns:
            self._oversleep_q_ns += SPIN_UP_NS
        else:
            self._oversleep_q_ns -= SPIN_DOWN_NS
        spin_ns = self._oversleep_q_ns + SPIN_MARGIN_NS
        self._spin_ns = min(max(spin_ns, SPIN_MIN_NS), self._spin_max_ns)



def _sleep_until_ns(t_ns: int) -> None:
    """Plain time.sleep until perf_counter_ns() reaches t_ns (the naive wait, and sleep-spin's coarse one)."""
    sleep_ns = t_ns - time.perf_counter_ns()
    if sleep_ns > 0:
        time.sleep(sleep_ns * 1e-9)
