"""Campaign throughput: the same cells run serially in this process, then on the process pool.

Prints one JSON object: {"runs", "workers", "duration_s", "repeat", "serial_s", "pool_s", "runs_per_s",
"speedup_vs_serial", "overhead_fraction", "cell_cpu_s_mean", "load_avg_1min"}, all from one invocation:
serial and pool runs alternate `repeat` times and the fastest of each counts (the machine is shared;
`load_avg_1min` at the start says how much).

- runs_per_s         cells per wall second on the pool
- speedup_vs_serial  serial wall time / pool wall time (goal on 2 cores, 2 workers: ≥ 1.8)
- overhead_fraction  engine time per cell that is not the cell's own work, as a fraction of a
                     cell's CPU time: (workers · pool_s − Σ cell wall time in the workers) / Σ cell
                     CPU time; it holds the pool's start-up, dispatch and the idle tail (goal ≤ 0.05)
Cells: the speed-step scenario with `duration_s` of simulated time, a grid over run.seed with a
little speed noise so every cell is a distinct run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hil.campaign.cell import METRICS, run_cell  # noqa: E402
from hil.campaign.cells import plan_campaign  # noqa: E402
from hil.campaign.engines import ProcessPool, default_workers  # noqa: E402
from hil.campaign.spec import load_campaign  # noqa: E402

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "speed-step.toml"


def _plan(runs: int, duration_s: float, folder: Path):
    path = folder / "throughput.toml"
    seeds = ", ".join(str(s) for s in range(1, runs + 1))
    path.write_text(f'[campaign]\nscenario = "{SCENARIO}"\n[set]\n"run.duration" = {duration_s}\n'
                    f'"plant.sensors.speed_noise_std" = 0.01\n[grid]\n"run.seed" = [{seeds}]\n')
    return plan_campaign(load_campaign(path, METRICS))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=40, help="cells per measurement")
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per cell")
    parser.add_argument("--workers", type=int, default=default_workers(), help="process pool size")
    parser.add_argument("--repeat", type=int, default=3, help="alternating serial/pool measurements; the fastest counts")
    args = parser.parse_args()
    load_avg = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as folder:
        plan = _plan(args.runs, args.duration, Path(folder))
    tasks = [plan.task(c) for c in plan.cells]

    serial_s = pool_s = float("inf")
    rows: list[dict] = []
    for _ in range(args.repeat):
        start = time.perf_counter()
        for task in tasks:
            run_cell(task)
        serial_s = min(serial_s, time.perf_counter() - start)
        start = time.perf_counter()
        these = [row for _, row in ProcessPool(args.workers).run(tasks)]
        elapsed = time.perf_counter() - start
        if elapsed < pool_s:
            pool_s, rows = elapsed, these

    busy_s = sum(r["wall_s"] for r in rows)
    cpu_s = sum(r["cpu_s"] for r in rows)
    print(json.dumps({
        "runs": len(rows),
        "workers": args.workers,
        "duration_s": args.duration,
        "repeat": args.repeat,
        "serial_s": serial_s,
        "pool_s": pool_s,
        "runs_per_s": len(rows) / pool_s,
        "speedup_vs_serial": serial_s / pool_s,
        "overhead_fraction": (args.workers * pool_s - busy_s) / cpu_s,
        "cell_cpu_s_mean": cpu_s / len(rows),
        "load_avg_1min": load_avg,
    }))


if __name__ == "__main__":
    main()
