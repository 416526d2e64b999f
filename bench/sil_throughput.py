"""Offline SIL throughput: simulated seconds per CPU second on the speed-step scenario.

Prints a JSON list, one object per control period: {"ts", "controller", "sim_s_per_cpu_s", "cpu_s", "sim_s"}.
Target (issue 2): ≥ 3 at Ts = 125 µs for the backstepping controller; motulator 0.18 reaches ≈ 0.30 on the
same machine class (platform-notes.md).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hil.config.scenario import load_scenario  # noqa: E402
from hil.engine.sil import run_sil  # noqa: E402

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "speed-step.toml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per run")
    parser.add_argument("--controller", default="backstepping", choices=("backstepping", "cascade-pi"))
    args = parser.parse_args()
    base = load_scenario(SCENARIO).with_controller(args.controller)
    rows = []
    for ts in (125e-6, 1e-3):
        run = dataclasses.replace(base.run, ts_s=ts, duration_s=args.duration)
        result = run_sil(dataclasses.replace(base, run=run))
        rows.append({
            "ts": ts,
            "controller": args.controller,
            "sim_s": args.duration,
            "cpu_s": result.cpu_s,
            "sim_s_per_cpu_s": args.duration / result.cpu_s,
        })
    print(json.dumps(rows))


if __name__ == "__main__":
    main()
