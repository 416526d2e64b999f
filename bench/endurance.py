"""Endurance: a long real-time `pmsm-bench up` with recording on, and whether its memory stays flat.

Runs `pmsm-bench up SCENARIO --mode realtime` (default scenarios/realtime-10s.toml, its duration set to
`--minutes`; embedded virtual bus, 1 kHz, the default recording: recording.rrd from the recorder
process, the trace streamed to trace.arrows) as a subprocess with its progress line on.  Each progress
line (one a second: the run's simulated time) is paired with the bench process's resident set size
(VmRSS of /proc/PID/status) and its recorder process's, so RSS is sampled against ticks done, not
wall time.  `--command simulate` measures `pmsm-bench simulate` of the scenario the same way.

The RSS slope is a least-squares line through the samples taken while the run ticks, after the first
`--warmup` fraction of it (imports, first chunks, the viewer's buffers): kB per tick.  Samples after the
last tick (the metrics computed from the trace file, the report) count for the peak only.

Prints one JSON object:
    command, mode, recorder, scenario, minutes (of bench time), ticks
    rss_slope_kb_per_tick          the fitted slope after warm-up (goal ≤ 0.05)
    rss_peak_mb                    the bench process's peak RSS (VmHWM), the metrics' pass at the end included
    rss_end_peak_mb, end_s         the largest RSS polled (every 0.2 s) after the last progress line — the end of
                                   the run: the metrics from the trace, the report — and how long that took
    rss_peak_running_mb, rss_start_mb, rss_end_mb   while it ticks (start: first sample after warm-up)
    recorder_rss_peak_mb           the recorder process (null without one)
    samples                        [ticks, rss_kB] pairs (at most 200, evenly thinned)
    deadline_misses, deadline_miss_fraction, lateness_p99_us
    rows_recorded, rows_dropped, frames_dropped (the CAN log with --can-log)
    disk_mb, disk_mb_per_hour      the run folder's size, and per hour of run
    exit_status
"""

from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "realtime-10s.toml"
PROGRESS = re.compile(r"t =\s*([0-9.]+) /")
MAX_SAMPLES = 200


def status_kb(pid: int, field: str) -> int | None:
    """A kB field of /proc/PID/status (VmRSS:, VmHWM:); None once the process has gone."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field):
                return int(line.split()[1])
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def rss_kb(pid: int) -> int | None:
    """VmRSS of `pid` [kB]; None once it has gone."""
    return status_kb(pid, "VmRSS:")


def recorder_pid(parent: int) -> int | None:
    """The PID of `parent`'s recorder process (hil.telemetry.recorder_process), if it runs."""
    try:
        for task in Path(f"/proc/{parent}/task").iterdir():
            for pid in (task / "children").read_text().split():
                if b"hil.telemetry.recorder_process" in Path(f"/proc/{pid}/cmdline").read_bytes():
                    return int(pid)
    except (FileNotFoundError, ProcessLookupError):
        return None
    return None


def slope_kb_per_tick(samples: list[tuple[float, int]], warmup: float) -> float | None:
    """Least-squares slope of rss_kB over ticks through the samples past the `warmup` fraction of the ticks."""
    if not samples:
        return None
    last = samples[-1][0]
    kept = [(k, r) for k, r in samples if k >= warmup * last]
    if len(kept) < 3 or kept[-1][0] == kept[0][0]:
        return None
    k, r = np.array(kept, dtype=float).T
    return float(np.polyfit(k, r, 1)[0])


def endurance(command: str, scenario: Path, minutes: float, out: Path, warmup: float, can_log: bool,
              mode: str = "realtime", recorder: str = "auto", rerun: str | None = None) -> dict:
    seconds = minutes * 60.0
    cmd = [sys.executable, "-m", "hil.commands.main", command, str(scenario), "--json", "--out", str(out),
           "--set", f"run.duration={seconds!r}", *(("--rerun", rerun) if rerun else ())]
    if command == "up":
        cmd += ["--mode", mode, "--recorder", recorder, "--bus", f"virtual:endurance-{out.name}",
                *(("--can-log",) if can_log else ())]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    samples: list[tuple[float, int]] = []
    recorder_peak = [0]
    stderr_tail: list[str] = []

    last_progress = [time.monotonic()]

    def read_progress() -> None:
        for line in proc.stderr:
            match = PROGRESS.search(line)
            if not match:
                stderr_tail.append(line)
                del stderr_tail[:-40]
                continue
            last_progress[0] = time.monotonic()
            rss = rss_kb(proc.pid)
            if rss is not None:
                samples.append((float(match.group(1)), rss))
            rec = recorder_pid(proc.pid)
            rec_rss = rss_kb(rec) if rec else None
            if rec_rss:
                recorder_peak[0] = max(recorder_peak[0], rec_rss)

    hwm = [0]
    polled: list[tuple[float, int]] = []  # (monotonic time, VmRSS kB) every 0.2 s, for the end's peak
    done = threading.Event()

    def watch_peak() -> None:  # VmHWM, the kernel's peak RSS: also the metrics' pass after the last progress line
        while not done.wait(0.2):
            peak, now = status_kb(proc.pid, "VmHWM:"), rss_kb(proc.pid)
            if peak is not None:
                hwm[0] = max(hwm[0], peak)
            if now is not None:
                polled.append((time.monotonic(), now))
                del polled[:-3000]  # the last 10 min: the end of any run

    reader = threading.Thread(target=read_progress, daemon=True)
    watcher = threading.Thread(target=watch_peak, daemon=True)
    reader.start()
    watcher.start()
    stdout = proc.stdout.read()
    ended = time.monotonic()
    done.set()
    proc.wait()
    reader.join()
    watcher.join()
    if proc.returncode not in (0, 1):
        raise RuntimeError(f"{command} exited {proc.returncode}: {''.join(stderr_tail)[-3000:]}")
    report = json.loads(stdout)
    ts = load_ts(scenario)
    total = scenario_ticks(seconds, ts)
    ticked = [(t_s / ts, rss) for t_s, rss in samples]
    running = [(k, r) for k, r in ticked if k < total - 0.5]  # after the last tick: the metrics' pass, not the run
    after = [r for k, r in running if k >= warmup * (running[-1][0] if running else 0)]
    disk = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    telemetry = report.get("telemetry", {}).get("run", {})
    thin = ticked[:: max(1, len(ticked) // MAX_SAMPLES)]
    hours = seconds / 3600.0
    return {
        "command": command, "mode": mode if command == "up" else None,
        "recorder": telemetry.get("recorder") if telemetry else None, "scenario": str(scenario.relative_to(ROOT) if scenario.is_relative_to(ROOT) else scenario),
        "minutes": minutes, "ticks": report.get("ticks", scenario_ticks(seconds, ts)),
        "rss_slope_kb_per_tick": slope_kb_per_tick(running, warmup),
        "rss_peak_mb": max([hwm[0], *(r for _, r in ticked)]) / 1024,
        "rss_peak_running_mb": max((r for _, r in running), default=0) / 1024,
        "rss_end_peak_mb": max((r for at, r in polled if at >= last_progress[0]), default=0) / 1024 or None,
        "end_s": ended - last_progress[0],
        "rss_start_mb": after[0] / 1024 if after else None, "rss_end_mb": after[-1] / 1024 if after else None,
        "recorder_rss_peak_mb": recorder_peak[0] / 1024 if recorder_peak[0] else None,
        "samples": [[round(k), r] for k, r in thin],
        "deadline_misses": report.get("deadline_misses"), "deadline_miss_fraction": report.get("deadline_miss_fraction"),
        "lateness_p99_us": report.get("lateness_p99_us"),
        "rows_recorded": telemetry.get("rows_recorded"), "rows_dropped": telemetry.get("rows_dropped"),
        "frames_dropped": (report.get("can_log") or {}).get("frames_dropped"),
        "disk_mb": disk / 1e6, "disk_mb_per_hour": disk / 1e6 / hours,
        "exit_status": proc.returncode,
    }


def load_ts(scenario: Path) -> float:
    sys.path.insert(0, str(ROOT))
    from hil.config.scenario import load_scenario

    return load_scenario(scenario).run.ts_s


def scenario_ticks(seconds: float, ts: float) -> int:
    return round(seconds / ts)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=60.0, help="run length [min] (default 60)")
    parser.add_argument("--scenario", type=Path, default=SCENARIO)
    parser.add_argument("--command", choices=("up", "simulate"), default="up")
    parser.add_argument("--warmup", type=float, default=0.25,
                        help="fraction of the run left out of the slope fit (default 0.25)")
    parser.add_argument("--can-log", action="store_true", help="also log every frame (up: <out>/bus.blf)")
    parser.add_argument("--mode", choices=("realtime", "lockstep"), default="realtime",
                        help="up's clock (default realtime; lockstep runs as fast as the frames go: more ticks per "
                             "minute for a memory check)")
    parser.add_argument("--recorder", choices=("auto", "thread", "process"), default="auto", help="up's --recorder")
    parser.add_argument("--rerun", metavar="SINK", help="the command's --rerun (default: its own, save)")
    parser.add_argument("--out", type=Path, help="keep the run folder here (default: a temporary folder)")
    args = parser.parse_args(argv)
    if args.out is not None:
        result = endurance(args.command, args.scenario.resolve(), args.minutes, args.out.resolve(), args.warmup,
                           args.can_log, args.mode, args.recorder, args.rerun)
    else:
        with tempfile.TemporaryDirectory(prefix="endurance-") as tmp:
            result = endurance(args.command, args.scenario.resolve(), args.minutes, Path(tmp) / "run", args.warmup,
                               args.can_log, args.mode, args.recorder, args.rerun)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
