"""Deadline misses of `pmsm-bench up --mode realtime` with recording on, against the same run with `--rerun off`.

Each arm is a whole `pmsm-bench up SCENARIO` subprocess (embedded virtual bus, 1 kHz; default
scenarios/realtime-10s.toml), the arms run in interleaved rounds (off, default, thread, off, default,
…) so every arm sees the same machine load:

    off       --rerun off                       (no telemetry: the floor)
    default   no option: what a user gets       (recording.rrd; `--recorder auto` → the recorder process)
    thread    --recorder thread                 (the in-process recorder, kept as an explicit choice)

Prints one JSON object:
    scenario, rounds, arms
    runs[arm]             per round: deadline_miss_fraction, deadline_misses, ticks, lateness_p99_us, recorder
    miss_fraction[arm]    the arm's misses over all its rounds / its ticks
    ratio_to_off[arm]     miss_fraction[arm] / miss_fraction["off"] (goal for default: ≤ 2)
    default_ok            default ≤ 2 × off and ≤ 1 % (the issue's goal)
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "realtime-10s.toml"
ARMS = {"off": ("--rerun", "off"), "default": (), "thread": ("--recorder", "thread")}


def run_arm(scenario: Path, arm: str, out: Path, duration: float | None) -> dict:
    cmd = [sys.executable, "-m", "hil.commands.main", "up", str(scenario), "--mode", "realtime", "--json",
           "--no-progress", "--out", str(out), "--bus", f"virtual:rtrec-{out.name}", *ARMS[arm],
           *(("--duration", repr(duration)) if duration else ())]
    proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600)
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{arm}: exit {proc.returncode}: {proc.stderr[-2000:]}")
    report = json.loads(proc.stdout)
    telemetry = report["telemetry"].get("run", {})
    return {"deadline_miss_fraction": report["deadline_miss_fraction"], "deadline_misses": report["deadline_misses"],
            "ticks": report["ticks"], "lateness_p99_us": report["lateness_p99_us"],
            "recorder": telemetry.get("recorder", "thread") if telemetry else "none", "rows_dropped": telemetry.get("rows_dropped", 0)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=SCENARIO)
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds of every arm (default 3)")
    parser.add_argument("--duration", type=float, help="override the scenario's duration [s]")
    parser.add_argument("--arms", default=",".join(ARMS), help=f"comma-separated subset of {','.join(ARMS)}")
    args = parser.parse_args(argv)
    arms = [a for a in args.arms.split(",") if a]
    runs: dict[str, list[dict]] = {arm: [] for arm in arms}
    with tempfile.TemporaryDirectory(prefix="rt-recording-") as tmp:
        for r in range(args.rounds):
            for arm in arms:
                runs[arm].append(run_arm(args.scenario, arm, Path(tmp) / f"{arm}-{r}", args.duration))
    fraction = {arm: sum(x["deadline_misses"] for x in rs) / max(sum(x["ticks"] for x in rs), 1)
                for arm, rs in runs.items()}
    off = fraction.get("off")
    ratio = {arm: (f / off if off else None) for arm, f in fraction.items()} if off is not None else {}
    result = {"scenario": str(args.scenario.relative_to(ROOT) if args.scenario.is_relative_to(ROOT) else args.scenario),
              "rounds": args.rounds, "arms": arms, "runs": runs, "miss_fraction": fraction, "ratio_to_off": ratio}
    if "default" in fraction and off is not None:
        result["default_ok"] = fraction["default"] <= max(2 * off, 1e-4) and fraction["default"] <= 0.01
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
