"""Soak: a long real-time bench run at 1 kHz with telemetry and the CAN log, and whether anything was lost.

`pmsm-bench up`'s embedded real-time configuration (hil.session.bench.run_bench: controller node and
plant emulator on a python-can virtual bus, FixedPeriodScheduler at 1 kHz) for `--seconds` (default
600: ten minutes), recording to a .rrd file and logging every frame to a BLF file, with the
recorder process (default) or the in-process recorder (`--recorder thread`).  Afterwards the
recording is read back (hil.telemetry.recording.read_rrd) and the log (can.LogReader).

Prints one JSON object:
    recorder, seconds, ticks, deadline_misses, lateness_p99_us, lateness_max_us
    rows_recorded, rows_shipped, rows_dropped (goal 0)
    rows_in_recording              controller rows read back from the .rrd (goal: = ticks)
    frames_logged, frames_in_log, frames_dropped (goal 0; frames_in_log read back = frames_logged)
    lost                           true if anything was dropped or is missing on read-back
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
from pathlib import Path

import can

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hil.config.scenario import load_scenario  # noqa: E402
from hil.session.bench import run_bench  # noqa: E402
from hil.telemetry.recording import read_rrd  # noqa: E402
from hil.telemetry.sink import SinkSpec  # noqa: E402

SCENARIO = ROOT / "scenarios" / "realtime-10s.toml"


def soak(seconds: float, recorder: str, out_dir: Path) -> dict:
    scenario = load_scenario(SCENARIO)
    scenario = dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration_s=seconds))
    log = out_dir / "bus.blf"
    run = run_bench(scenario, f"virtual:soak-{os.getpid()}", True, out_dir, rerun=SinkSpec("save"), progress=False,
                    can_log=log, recorder=recorder)
    report = run.report
    telemetry = report["telemetry"]["run"]
    rows_in_recording = read_rrd(report["recording"]).series["/speed/omega_m"][0].size
    frames_in_log = sum(1 for _ in can.LogReader(log))
    can_log = report["can_log"]
    lost = (telemetry["rows_dropped"] != 0 or telemetry["rows_shipped"] != telemetry["rows_recorded"]
            or rows_in_recording != report["ticks"] or can_log["frames_dropped"] != 0
            or frames_in_log != can_log["frames_written"])
    return {
        "recorder": recorder, "seconds": seconds, "ticks": report["ticks"],
        "deadline_misses": report["deadline_misses"], "lateness_p99_us": report["lateness_p99_us"],
        "lateness_max_us": report["lateness_max_us"],
        "rows_recorded": telemetry["rows_recorded"], "rows_shipped": telemetry["rows_shipped"],
        "rows_dropped": telemetry["rows_dropped"], "rows_in_recording": int(rows_in_recording),
        "frames_logged": can_log["frames_written"], "frames_in_log": frames_in_log,
        "frames_dropped": can_log["frames_dropped"], "faults": report["faults"], "lost": lost,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=600.0, help="run length (default 600 s: ten minutes)")
    parser.add_argument("--recorder", choices=("thread", "process"), default="process",
                        help="the recorder process (default) or the in-process recorder")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="telemetry-soak-") as tmp:
        result = soak(args.seconds, args.recorder, Path(tmp))
    print(json.dumps(result))
    return 1 if result["lost"] else 0


if __name__ == "__main__":
    sys.exit(main())
