"""Cost of one `pmsm-bench tune` trial: a short study of a controller on a campaign, in a temporary folder.

Prints one JSON object: {"campaign", "controller", "trials", "workers", "cells_per_trial",
"cell_cpu_s_per_trial", "worker_cpu_s_per_trial", "parent_cpu_s_per_trial", "wall_s_per_trial",
"trials_200_wall_min", "load_avg_1min"}:

- cell_cpu_s_per_trial     the median over the trials of the cells' own CPU time (their rows' cpu_s)
- worker_cpu_s_per_trial   CPU time of the process pool's workers per trial (cells + their dispatch)
- parent_cpu_s_per_trial   CPU time of this process per trial (Optuna, the plan, scoring, the rows)
- wall_s_per_trial         wall time per trial; trials_200_wall_min = 200 of them, in minutes
  (issue #24: ≥ 200 trials per controller should take minutes once the compiled core lands)

The warm-up cell (tune's own, so forked workers inherit the loaded kernels) is not counted.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.campaign.cell import METRICS  # noqa: E402
from hil.campaign.engines import ProcessPool  # noqa: E402
from hil.campaign.spec import load_campaign  # noqa: E402
from hil.tuning.study import run_study  # noqa: E402
from hil.tuning.trial import TuningTarget  # noqa: E402


def _cpu(who: int) -> float:
    usage = resource.getrusage(who)
    return usage.ru_utime + usage.ru_stime


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--campaign", default=str(ROOT / "campaigns" / "train.toml"))
    parser.add_argument("--controller", default="cascade-pi")
    parser.add_argument("--trials", type=int, default=3)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--duration", type=float, help="override run.duration of every cell [s]")
    args = parser.parse_args()
    campaign = load_campaign(args.campaign, METRICS)
    if args.duration is not None:
        campaign = campaign.with_set({"run.duration": args.duration})
    target = TuningTarget.of(campaign, args.controller)
    target.warm_up()
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="pmsm-tune-bench-") as out:
        parent0, children0, wall0 = _cpu(resource.RUSAGE_SELF), _cpu(resource.RUSAGE_CHILDREN), time.perf_counter()
        run = run_study(target, ProcessPool(args.workers), Path(out), args.trials, 1, progress=False)
        wall = time.perf_counter() - wall0
        parent, children = _cpu(resource.RUSAGE_SELF) - parent0, _cpu(resource.RUSAGE_CHILDREN) - children0
    n = len(run.trials)
    print(json.dumps({
        "campaign": args.campaign, "controller": args.controller, "trials": n, "workers": args.workers,
        "cells_per_trial": len(target.cell_ids),
        "cell_cpu_s_per_trial": statistics.median(t.user_attrs["cpu_s"] for t in run.trials),
        "worker_cpu_s_per_trial": children / n, "parent_cpu_s_per_trial": parent / n, "wall_s_per_trial": wall / n,
        "trials_200_wall_min": 200 * wall / n / 60.0, "load_avg_1min": load,
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
