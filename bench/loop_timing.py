"""Wake-up precision of the fixed-period scheduler, per strategy, at 1 kHz and 10 kHz, in one run.

Usage: ``python bench/loop_timing.py [--seconds N] [--rates 1000,10000]``.
Prints a JSON list, one object per (rate_hz, strategy): ``rate_hz``, ``strategy``
(``naive`` = plain `time.sleep`, normal scheduler, gc on), ``p50_us``, ``p99_us``,
``max_us`` (wake lateness), ``overrun_fraction`` (missed deadlines / deadlines),
``cpu_fraction`` (loop thread CPU time / wall time), plus ``chosen`` (the strategy
``auto`` resolves to), ``realtime`` (SCHED_FIFO granted), ``cpu``, ``spin_us``,
``ticks``, ``deadline_misses``, ``load_avg_1min`` (other load on the machine).
The non-naive strategies run with SCHED_FIFO (when permitted), pinned to the
last allowed CPU, gc frozen and the default (adaptive) spin window; the tick
does nothing, so the figures are the wake-up alone.  The strategies of one rate
take turns in 1-s slices, in reversed order every other round, so that bursts
of load on a shared machine hit all of them alike; compare them as ratios
within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hil.clock.loopstats import LoopSummary, percentile, sorted_seconds  # noqa: E402
from hil.clock.rt import allowed_cpus  # noqa: E402
from hil.clock.scheduler import AUTO_STRATEGY, FixedPeriodScheduler  # noqa: E402

CANDIDATES = ("sleep-spin", "timerfd", "naive")
#: the strategies take turns in slices of this length, so bursts of machine noise hit all of them alike
SLICE_S = 1.0


def _idle_tick(k: int, t_due_s: float) -> None:
    return None


class _Totals:
    """One strategy's figures summed over its slices."""

    def __init__(self) -> None:
        self.lateness_ns: list[int] = []
        self.ticks_run = 0
        self.deadline_misses = 0
        self.lateness_max_s = 0.0
        self.elapsed_s = 0.0
        self.cpu_s = 0.0

    def add(self, scheduler: FixedPeriodScheduler, summary: LoopSummary) -> None:
        self.lateness_ns += scheduler.stats.lateness_samples_ns()
        self.ticks_run += summary.ticks_run
        self.deadline_misses += summary.deadline_misses
        self.lateness_max_s = max(self.lateness_max_s, summary.lateness_max_s)
        self.elapsed_s += summary.elapsed_s
        self.cpu_s += summary.cpu_fraction * summary.elapsed_s


def _scheduler(rate_hz: float, strategy: str, cpu: int | None, n_ticks: int) -> FixedPeriodScheduler:
    tuned = strategy != "naive"
    return FixedPeriodScheduler(
        1.0 / rate_hz,
        strategy=strategy,
        realtime=tuned,
        cpu=cpu if tuned else None,
        freeze_gc=tuned,
        stats_capacity=n_ticks,
    )


def measure(rate_hz: float, seconds: float, cpu: int | None) -> list[dict]:
    """Run every candidate for `seconds` at `rate_hz`, taking turns in slices; one JSON row each."""
    slice_ticks = max(1, round(min(SLICE_S, seconds) * rate_hz))
    n_slices = max(1, round(seconds * rate_hz / slice_ticks))
    schedulers = {strategy: _scheduler(rate_hz, strategy, cpu, slice_ticks) for strategy in CANDIDATES}
    totals = {strategy: _Totals() for strategy in CANDIDATES}
    load_avg_1min = os.getloadavg()[0]
    for i in range(n_slices):
        for strategy in CANDIDATES if i % 2 == 0 else CANDIDATES[::-1]:
            scheduler = schedulers[strategy]
            totals[strategy].add(scheduler, scheduler.run(_idle_tick, n_ticks=slice_ticks))
    rows = []
    for strategy, scheduler in schedulers.items():
        total = totals[strategy]
        lateness_s = sorted_seconds(total.lateness_ns)
        due = total.ticks_run + total.deadline_misses
        rows.append(
            {
                "rate_hz": rate_hz,
                "strategy": strategy,
                "p50_us": percentile(lateness_s, 50.0) * 1e6,
                "p99_us": percentile(lateness_s, 99.0) * 1e6,
                "max_us": total.lateness_max_s * 1e6,
                "overrun_fraction": total.deadline_misses / due,
                "cpu_fraction": total.cpu_s / total.elapsed_s if total.elapsed_s > 0 else 0.0,
                "chosen": strategy == AUTO_STRATEGY,
                "realtime": scheduler.rt_report.fifo_priority is not None,
                "cpu": scheduler.rt_report.cpu,
                "spin_us": scheduler.spin_s * 1e6,
                "ticks": total.ticks_run,
                "deadline_misses": total.deadline_misses,
                "load_avg_1min": load_avg_1min,
            }
        )
    return rows


def _rates(text: str) -> list[float]:
    try:
        rates = [float(part) for part in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"--rates wants comma-separated numbers in Hz, got {text!r}") from None
    if not rates or any(not 1.0 <= rate <= 100_000.0 for rate in rates):
        raise argparse.ArgumentTypeError(f"--rates: each rate must be within 1..100000 Hz, got {text!r}")
    return rates


def _seconds(text: str) -> float:
    try:
        seconds = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--seconds wants a number, got {text!r}") from None
    if not 0.0 < seconds <= 3600.0:
        raise argparse.ArgumentTypeError(f"--seconds must be within (0, 3600], got {text!r}")
    return seconds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=_seconds, default=20.0, help="run time per (rate, strategy) [s], default 20")
    parser.add_argument("--rates", type=_rates, default=[1000.0, 10000.0], help="loop rates [Hz], default 1000,10000")
    args = parser.parse_args(argv)
    cpus = allowed_cpus()
    cpu = max(cpus) if cpus else None
    rows = [row for rate in args.rates for row in measure(rate, args.seconds, cpu)]
    json.dump(rows, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
