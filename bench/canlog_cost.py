"""What `--can-log` costs: µs per logged frame, and the 1-kHz loop's tick and wake-up with the log on vs off.

Two measurements, both on python-can virtual buses (the embedded bench's):

- tight: `send` then `recv` of one frame between two buses, back to back, plain vs through
  drivers.canlog.LoggedBus, in bursts between the writer's wake-ups; ``frame_us`` is the
  difference per frame (one send and one receive are two frames); ``write_us`` is the writer
  thread's CPU time per frame, spent in the same process (it shares the interpreter lock).
- paced: `pmsm-bench up`'s embedded real-time configuration (ControllerNode, backstepping, the
  plant emulator run cooperatively before each tick, FixedPeriodScheduler at 1 kHz), the node's
  bus switched between the plain bus and the logged one every SEGMENT_TICKS ticks, so both see
  the same machine noise; the writer thread writes what the logged segments queued (≤ 50 ms late,
  so its work also falls into the first ticks of an unlogged segment: the on/off difference of
  the wake-up lateness bounds its effect from below).

Prints one JSON object:
    format                         the log format (file suffix)
    frame_us                       added µs per logged frame, in the node's thread (tight)
    write_us                       CPU µs the writer spends per frame (formatting and writing the file)
    tick_us_off, tick_us_on        median µs of the node's tick with the plain / the logged bus
    tick_us_off_p99, tick_us_on_p99
    lateness_us_off_p99, lateness_us_on_p99   wake-up lateness of the tick (scheduler's deadline → tick start)
    frames_logged, frames_dropped (goal 0), ticks, deadline_misses
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import can

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.bus import open_bus  # noqa: E402
from drivers.canlog import LOG_FORMATS, WRITE_PERIOD_S, FrameLog, LoggedBus  # noqa: E402
from drivers.protocol import Codec  # noqa: E402
from hil.clock.scheduler import FixedPeriodScheduler  # noqa: E402
from hil.config.scenario import load_scenario  # noqa: E402
from hil.engine.controller_node import CONSUMES, ControllerNode  # noqa: E402
from hil.engine.loops import FixedPeriodTick  # noqa: E402
from hil.session.bench import PlantHandle  # noqa: E402

SCENARIO = ROOT / "scenarios" / "realtime-10s.toml"
SEGMENT_TICKS = 250
#: send/recv pairs per timed burst of the tight measurement (well inside the writer's 50-ms period)
BURST_PAIRS = 500
NODE_ID = 1


def percentile(values: list[int], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def tight_frame_us(path: Path, n: int) -> tuple[float, float]:
    """(µs added per logged frame in the caller, writer CPU µs per frame): send + recv pairs, plain vs logged.

    Bursts of BURST_PAIRS pairs, each shorter than the writer's period and started right after it
    wrote, so the writer thread does not run inside a timed burst; the fastest burst of each kind
    (as timeit: the least disturbed by other processes).
    """
    channel = f"canlog-tight-{os.getpid()}"
    with can.Bus(interface="virtual", channel=channel) as tx, can.Bus(interface="virtual", channel=channel) as rx:
        log = FrameLog(path, "virtual0")
        logged = (LoggedBus(tx, log), LoggedBus(rx, log))
        per_pair_ns: tuple[list[float], list[float]] = ([], [])
        for _ in range(max(1, n // BURST_PAIRS)):
            for on, (sender, receiver) in enumerate(((tx, rx), logged)):
                time.sleep(WRITE_PERIOD_S * 1.2)
                per_pair_ns[on].append(_burst_ns(sender, receiver) / BURST_PAIRS)
        log.close()
        frames = log.frames_rx + log.frames_tx
    plain, with_log = (min(v) for v in per_pair_ns)
    return (with_log - plain) / 2 / 1e3, log.write_cpu_s / frames * 1e6


def _burst_ns(sender, receiver) -> int:
    """ns for BURST_PAIRS sends (a fresh can.Message each, as the nodes send) and receives."""
    clock = time.perf_counter_ns
    message = can.Message
    a = clock()
    for _ in range(BURST_PAIRS):
        sender.send(message(arbitration_id=0x22, data=b"\0\0\0\0\0\0", is_extended_id=False))
        receiver.recv(0.0)
    return clock() - a


class SegmentSwitch:
    """Wraps the node's tick: the plain bus in even segments, the logged one in odd; tick and lateness timed."""

    def __init__(self, node: ControllerNode, plain, logged: LoggedBus, stats, before_tick) -> None:
        self.node = node
        self.buses = (plain, logged)
        self.tick_ns: tuple[list[int], list[int]] = ([], [])
        self.late_ns: tuple[list[int], list[int]] = ([], [])
        self._tick = FixedPeriodTick(node, node.stop_event.is_set, stats)
        self._before_tick = before_tick

    def tick(self, k: int, t_due_s: float) -> bool:
        self._before_tick(k)
        on = (k // SEGMENT_TICKS) % 2
        self.node.endpoint.bus = self.buses[on]
        a = time.perf_counter_ns()
        self.late_ns[on].append(a - round(t_due_s * 1e9))
        keep_going = self._tick(k, t_due_s)
        self.tick_ns[on].append(time.perf_counter_ns() - a)
        return keep_going


def paced(path: Path, seconds: float) -> dict:
    scenario = load_scenario(SCENARIO)
    scenario = dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration_s=seconds))
    spec = f"virtual:canlog-cost-{os.getpid()}"
    codec = Codec(NODE_ID)
    plain = open_bus(spec, receive_ids=[codec.ids[m] for m in CONSUMES])
    logged = LoggedBus(plain, FrameLog(path, "virtual0"))
    node = ControllerNode(plain, codec, scenario)
    plant = PlantHandle(scenario, spec, True, NODE_ID)
    node.plant_alive = plant.alive
    scheduler = FixedPeriodScheduler(scenario.run.ts_s)
    switch = SegmentSwitch(node, plain, logged, scheduler.stats, plant.before_tick)
    try:
        node.enable()
        scheduler.run(switch.tick, stop=node.stop_event)
    finally:
        node.endpoint.bus = plain
        node.shutdown()
        plant.stop()
        logged.shutdown()
    stats = logged.log.stats()
    (tick_off, tick_on), (late_off, late_on) = switch.tick_ns, switch.late_ns
    return {
        "tick_us_off": round(percentile(tick_off, 0.5) / 1e3, 3),
        "tick_us_on": round(percentile(tick_on, 0.5) / 1e3, 3),
        "tick_us_off_p99": round(percentile(tick_off, 0.99) / 1e3, 3),
        "tick_us_on_p99": round(percentile(tick_on, 0.99) / 1e3, 3),
        "lateness_us_off_p99": round(percentile(late_off, 0.99) / 1e3, 3),
        "lateness_us_on_p99": round(percentile(late_on, 0.99) / 1e3, 3),
        "frames_logged": stats["frames_written"],
        "frames_dropped": stats["frames_dropped"],
        "ticks": len(tick_off) + len(tick_on),
        "deadline_misses": node.deadline_misses,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--format", default=".blf", choices=LOG_FORMATS, help="log format (default .blf)")
    parser.add_argument("--seconds", type=float, default=6.0, help="paced run length (default 6 s)")
    parser.add_argument("--frames", type=int, default=10000, help="send/recv pairs of the tight measurement")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="canlog-cost-") as tmp:
        frame_us, write_us = tight_frame_us(Path(tmp) / f"tight{args.format}", args.frames)
        result = {"format": args.format, "frame_us": round(frame_us, 3), "write_us": round(write_us, 3),
                  **paced(Path(tmp) / f"paced{args.format}", args.seconds)}
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
