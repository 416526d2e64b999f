#!/usr/bin/env python3
"""Measure the micro-VM harness: boot-and-run time and the guest's Python slowdown; print JSON.

    python3 tests/vm/measure.py [--runs N]

- ``boot_and_run_s``: wall time of ``run-in-vcan-vm true`` (boot, mount, vcan set-up, power-off), min and median.
- ``slowdown``: the same CPU-bound pure-Python kernel (float arithmetic and ``math``, the shape of a
  control step) timed on the host and inside the guest, best of 5 repetitions each; ratio guest/host.
- ``import_slowdown``: ``python -c "import can"`` wall time, guest/host (9p file access plus CPU).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

HARNESS = Path(__file__).resolve().parent / "run-in-vcan-vm"
KERNEL = """
import math, time
def kernel(n):
    x, y = 0.1, 0.2
    for k in range(n):
        x, y = math.cos(y) * 0.5 + x * 0.25, math.sin(x) * 0.5 - y * 0.125 + k * 1e-9
    return x + y
best = min((lambda t: (kernel(200000), time.perf_counter() - t)[1])(time.perf_counter()) for _ in range(5))
t = time.perf_counter(); import can; t_import = time.perf_counter() - t
print(best, t_import)
"""


def wall(command: list[str]) -> tuple[float, str]:
    start = time.perf_counter()
    out = subprocess.run(command, capture_output=True, text=True, check=True).stdout
    return time.perf_counter() - start, out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="boot-and-run repetitions (default 3)")
    args = parser.parse_args()
    boots = [wall([str(HARNESS), "true"])[0] for _ in range(args.runs)]
    python = [sys.executable, "-c", KERNEL]
    host_kernel_s, host_import_s = map(float, wall(python)[1].split())
    guest_kernel_s, guest_import_s = map(float, wall([str(HARNESS), *python])[1].split())
    print(json.dumps({
        "boot_and_run_s": {"min": round(min(boots), 2), "median": round(statistics.median(boots), 2), "runs": len(boots)},
        "host_kernel_s": round(host_kernel_s, 4),
        "guest_kernel_s": round(guest_kernel_s, 4),
        "slowdown": round(guest_kernel_s / host_kernel_s, 1),
        "host_import_can_s": round(host_import_s, 3),
        "guest_import_can_s": round(guest_import_s, 3),
        "import_slowdown": round(guest_import_s / host_import_s, 1),
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
