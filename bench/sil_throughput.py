"""Offline SIL throughput: simulated seconds per CPU second on the speed-step scenario, compiled and interpreted.

Prints one JSON object: {"rows": [{"ts", "controller", "mode", "sil_path", "sim_s", "cpu_s", "sim_s_per_cpu_s"},
...], "speedup": {"<controller>@<ts>": compiled / interpreted}, "loop_speedup": {...: compiled / python-faces}}.
Modes: "compiled" is run_sil's default, the compiled offline loop (hil.engine.sil_loop); "python-faces" the
per-tick Python loop over the compiled kernels (run_sil(compiled=False)); both run in this process (kernels
warmed up before the timed loop, docs/timing.md). "interpreted" rows run in a child process with
NUMBA_DISABLE_JIT=1, the same source run by the interpreter, in the same round. Targets (issue 18):
≥ 100 simulated s per CPU s at Ts = 125 µs for both built-in controllers and ≥ 20× the interpreted path.

    python bench/sil_throughput.py [--duration S] [--controller NAME ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.config.scenario import load_scenario  # noqa: E402
from hil.engine.sil import run_sil  # noqa: E402

SCENARIO = ROOT / "scenarios" / "speed-step.toml"
CONTROLLERS = ("backstepping", "cascade-pi")
PERIODS_S = (125e-6, 1e-3)


def measure(controllers: list[str], duration_s: float, mode: str) -> list[dict]:
    """One run per controller and period in this process; `mode` labels the rows ("python-faces": compiled=False)."""
    rows = []
    for controller in controllers:
        base = load_scenario(SCENARIO).with_controller(controller)
        for ts in PERIODS_S:
            run = dataclasses.replace(base.run, ts_s=ts, duration_s=duration_s)
            result = run_sil(dataclasses.replace(base, run=run), compiled=False if mode == "python-faces" else None)
            rows.append({"ts": ts, "controller": controller, "mode": mode, "sil_path": result.sil_path,
                         "sim_s": duration_s, "cpu_s": result.cpu_s, "sim_s_per_cpu_s": duration_s / result.cpu_s})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.0, help="simulated seconds per compiled run (default 2)")
    parser.add_argument("--interpreted-duration", type=float, default=0.5,
                        help="simulated seconds per interpreted run (default 0.5)")
    parser.add_argument("--controller", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    parser.add_argument("--mode", choices=("both", "compiled", "interpreted"), default="both",
                        help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.mode == "interpreted" or os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        print(json.dumps(measure(args.controller, args.interpreted_duration, "interpreted")))
        return
    rows = measure(args.controller, args.duration, "compiled")
    rows += measure(args.controller, args.interpreted_duration, "python-faces")
    if args.mode == "both":
        child = subprocess.run(
            [sys.executable, __file__, "--mode", "interpreted", "--interpreted-duration",
             str(args.interpreted_duration), "--controller", *args.controller],
            env={**os.environ, "NUMBA_DISABLE_JIT": "1"}, capture_output=True, text=True, check=True)
        rows += json.loads(child.stdout)
    rate = {(r["controller"], r["ts"], r["mode"]): r["sim_s_per_cpu_s"] for r in rows}
    speedup = {f"{c}@{ts:g}": rate[c, ts, "compiled"] / rate[c, ts, "interpreted"]
               for c in args.controller for ts in PERIODS_S if (c, ts, "interpreted") in rate}
    loop_speedup = {f"{c}@{ts:g}": rate[c, ts, "compiled"] / rate[c, ts, "python-faces"]
                    for c in args.controller for ts in PERIODS_S}
    print(json.dumps({"rows": rows, "speedup": speedup, "loop_speedup": loop_speedup}))


if __name__ == "__main__":
    main()
