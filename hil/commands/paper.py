"""`pmsm-bench paper manipulator`: the paper's example 1 and its gain sweep (computation: hil.paper.manipulator).

Exit status: 0 every row kept the filter errors inside the barrier (max |e|/w < 1), 1 otherwise, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys

from hil.commands import options, status
from hil.errors import ConfigError
from hil.paper.manipulator import manipulator_sweep
from hil.session.progress import Progress


def add_paper_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("example", choices=("manipulator",), help="which example of the paper")
    options.add_json(parser, "each row")
    parser.add_argument("--sampled", type=float, metavar="TS", default=None,
                        help="run the sampled controller with period TS [s] (ZOH) instead of continuous time")
    parser.add_argument("--duration", type=options.duration_s, default=20.0, metavar="S",
                        help="simulated time of each row [s] (default 20, the paper's)")
    parser.add_argument("--eps-floor", type=float, default=0.0, help="floor on ε(t) (default 0: the paper's law)")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    options.add_no_progress(parser)


def run_paper(args: argparse.Namespace) -> int:
    if args.sampled is not None and not (0.0 < args.sampled <= 0.05):
        raise ConfigError("--sampled", f"must be a sample period in (0, 0.05] s, got {args.sampled}")
    if not args.eps_floor >= 0.0:
        raise ConfigError("--eps-floor", f"must be >= 0, got {args.eps_floor}")
    if args.jobs < 1:
        raise ConfigError("--jobs", f"must be >= 1, got {args.jobs}")
    position = [0, 0]

    def at(done: int, total: int) -> None:
        position[:] = done, total

    with Progress(lambda: f"  paper manipulator: {position[0]} of {position[1] or '?'} parameter sets done",
                  not args.no_progress):
        rows = manipulator_sweep(args.duration, args.sampled, args.eps_floor, args.jobs, at)
    if args.json:
        for row in rows:
            print(json.dumps(row))
    else:
        keys = ("k", "xi", "r", "o", "lam", "mean_abs_eta1", "mean_abs_e1", "mean_abs_e2", "rms_eta1", "max_e_over_w")
        print("  ".join(f"{k:>13}" for k in keys))
        for row in rows:
            print("  ".join(f"{row[k]:13.4g}" for k in keys))
    sys.stdout.flush()
    return status.PASSED if all(row["max_e_over_w"] < 1.0 for row in rows) else status.FAILED
