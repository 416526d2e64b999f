"""Wake-up precision of the fixed-period scheduler, per strategy, at 1 kHz and 10 kHz, in one run.

Usage: ``python bench/loop_timing.py [--seconds N] [--rates 1000,10000]``.
Prints a JSON list, one object per (rate_hz, strategy): ``rate_hz``, ``strategy``
(``naive`` = plain `time.sleep`, normal scheduler, gc on), ``p50_us``, ``p99_us``,
``max_us`` (wake lateness), ``overrun_fraction`` (missed deadlines / deadlines),
``cpu_fraction`` (loop thread CPU time / wall time), plus ``chosen`` (the strategy
``auto`` resolves to), ``realtime`` (SCHED_FIFO granted), ``cpu``, ``spin_us``,
``ticks``, ``deadline_misses``, ``load_avg_1min`` (other load on the machine).
The non-naive strategies run with SCHED_FIFO (when permitted), pinned to the
last allowed CPU and with gc frozen; the tick does nothing, so the figures are
the wake-up alone.  Compare strategies as ratios within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from hil.rt import allowed_cpus  # noqa: E402
from hil.scheduler import AUTO_STRATEGY, FixedPeriodScheduler  # noqa: E402

CANDIDATES = ("sleep-spin", "timerfd", "naive")


def _idle_tick(k: int, t_due_s: float) -> None:
    return None


def measure(rate_hz: float, strategy: str, seconds: float, cpu: int | None) -> dict:
    """Run the scheduler for `seconds` at `rate_hz` with `strategy`; return the JSON row."""
    period_s = 1.0 / rate_hz
    n_ticks = max(1, round(seconds * rate_hz))
    tuned = strategy != "naive"
    scheduler = FixedPeriodScheduler(
        period_s,
        strategy=strategy,
        realtime=tuned,
        cpu=cpu if tuned else None,
        freeze_gc=tuned,
        stats_capacity=n_ticks,
    )
    load_avg_1min = os.getloadavg()[0]
    summary = scheduler.run(_idle_tick, n_ticks=n_ticks)
    return {
        "rate_hz": rate_hz,
        "strategy": strategy,
        "p50_us": summary.lateness_p50_s * 1e6,
        "p99_us": summary.lateness_p99_s * 1e6,
        "max_us": summary.lateness_max_s * 1e6,
        "overrun_fraction": summary.overrun_fraction,
        "cpu_fraction": summary.cpu_fraction,
        "chosen": strategy == AUTO_STRATEGY,
        "realtime": scheduler.rt_report.fifo_priority is not None,
        "cpu": scheduler.rt_report.cpu,
        "spin_us": scheduler.spin_s * 1e6,
        "ticks": summary.ticks_run,
        "deadline_misses": summary.deadline_misses,
        "load_avg_1min": load_avg_1min,
    }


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
    rows = [measure(rate, strategy, args.seconds, cpu) for rate in args.rates for strategy in CANDIDATES]
    json.dump(rows, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
