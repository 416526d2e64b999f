"""What telemetry costs the control loop: µs per tick with the recorder on vs off, in the same run.

The real thing, not a stand-in: `pmsm-bench up`'s embedded real-time configuration (a
`ControllerNode` with the backstepping controller on a python-can virtual bus, the plant emulator
run cooperatively before each tick, `FixedPeriodScheduler` at 1 kHz).  The node's recorder is
switched on and off in alternating 37-tick segments (not a divisor of the 50-ms batch period, so
shipping falls in both kinds), so both sides see the same machine noise; the shipper thread sends
to a temporary .rrd file throughout.  Timed with perf_counter_ns around the node's own tick
(`hil.engine.loops.FixedPeriodTick`: drain, control step, trace row, VOLTAGE, telemetry row, slow
frames), and, inside it, around the telemetry call alone (`_telemetry`: loop and bus tuples,
`record_controller`).
The plant records no truth here (in the vcan bench it is another process).

`--recorder process` measures the recorder process instead (hil.telemetry.recorder_client: rows
into shared memory, shipping in another process); `ship_cpu_fraction` is then that process's.

Prints one JSON object:
    recorder                       thread | process
    tick_us_off, tick_us_on        median µs of the node's whole tick without / with the recorder
    tick_delta_us                  tick_us_on − tick_us_off; on this VM it moves by ±1 µs from run
                                   to run (a 65-µs tick whose host noise is far larger than the
                                   cost), so it bounds the cost only loosely
    telemetry_call_us_off, telemetry_call_us_on
                                   median µs of the telemetry call alone, in place in the tick
                                   (off: the call and its early return)
    record_us                      telemetry_call_us_on − telemetry_call_us_off: what the loop pays
                                   per tick for telemetry (the goal is ≤ 2 µs); stable to ±0.2 µs
    tick_us_off_p99, tick_us_on_p99, tick_p99_delta_us (on − off; with --segment-ticks 500 --settle-ticks 60
                                   the shipping stays in the on segments: what shipping adds at p99,
                                   goal ≤ 5 µs with --recorder process)
    lateness_us_off_p99, lateness_us_on_p99   the tick's wake-up lateness (deadline → tick start) at p99
    record_us_tight                µs per record_controller call in a tight loop (no pacing)
    rows_recorded, rows_shipped, rows_dropped (goal 0)
    ship_cpu_fraction              shipper-thread CPU seconds per wall second while recording
    deadline_misses, ticks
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.bus import open_bus  # noqa: E402
from drivers.protocol import Codec  # noqa: E402
from hil.engine.controller_node import CONSUMES, ControllerNode  # noqa: E402
from hil.engine.loops import FixedPeriodTick  # noqa: E402
from hil.telemetry.sink import SinkSpec, open_sink  # noqa: E402
from hil.config.scenario import load_scenario  # noqa: E402
from hil.clock.scheduler import FixedPeriodScheduler  # noqa: E402
from hil.telemetry.recorder import TelemetryRecorder  # noqa: E402
from hil.telemetry.recorder_client import RecorderProcess  # noqa: E402
from hil.session.bench import PlantHandle  # noqa: E402

SCENARIO = ROOT / "scenarios" / "realtime-10s.toml"
SEGMENT_TICKS = 37
NODE_ID = 1


def percentile(values: list[int], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


class SegmentTimer:
    """The node's fixed-period tick, preceded by the embedded plant's: recorder on in odd segments, the
    node's tick and its telemetry call timed."""

    def __init__(self, node: ControllerNode, recorder: TelemetryRecorder, stats, before_tick,
                 segment_ticks: int = SEGMENT_TICKS, settle_ticks: int = 0) -> None:
        self.node = node
        self.recorder = recorder
        self.segment_ticks = segment_ticks
        self.settle_ticks = settle_ticks
        self.tick_ns: tuple[list[int], list[int]] = ([], [])
        self.late_ns: tuple[list[int], list[int]] = ([], [])
        self.call_ns: tuple[list[int], list[int]] = ([], [])
        self._tick = FixedPeriodTick(node, node.stop_event.is_set, stats)
        self._before_tick = before_tick
        self._telemetry = node._telemetry
        self._on = 0
        node._telemetry = self.telemetry

    def tick(self, k: int, t_due_s: float) -> bool:
        self._before_tick(k)
        self._on = (k // self.segment_ticks) % 2
        self.node.recorder = self.recorder if self._on else None
        a = time.perf_counter_ns()
        keep_going = self._tick(k, t_due_s)
        if k % self.segment_ticks >= self.settle_ticks:
            self.tick_ns[self._on].append(time.perf_counter_ns() - a)
            self.late_ns[self._on].append(a - round(t_due_s * 1e9))
        return keep_going

    def telemetry(self) -> None:
        a = time.perf_counter_ns()
        self._telemetry()
        self.call_ns[self._on].append(time.perf_counter_ns() - a)


def tight_record_us(recorder, signals, n: int = 20000) -> float:
    """µs per snapshot + record_controller call, back to back (warm caches), on a recorder of its own."""
    clock = time.perf_counter_ns
    a = clock()
    for k in range(n):
        recorder.record_controller(k * 1e-3, signals.snapshot(), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0))
    return (clock() - a) / n / 1e3


class _InProcess:
    """The in-process recorder (hil.telemetry.recorder): a shipper thread of this process."""

    def __init__(self, path: Path) -> None:
        self.sink = open_sink(SinkSpec("save", path=path))
        self.recorder = TelemetryRecorder(self.sink.stream, prefix="bench")
        self.tight = TelemetryRecorder(self.sink.stream, prefix="tight")

    def ship_cpu_s(self) -> float:
        return self.recorder.ship_cpu_s

    def close(self) -> dict:
        self.recorder.close()
        self.tight.close()
        self.sink.close()
        return self.recorder.stats()


class _OffLoop:
    """The recorder process (hil.telemetry.recorder_client): shipping in another process, fed through shared memory."""

    def __init__(self, path: Path) -> None:
        self.process = RecorderProcess(SinkSpec("save", path=path), save_path=path, prefixes=("bench", "tight"))
        self.recorder = self.process.recorders["bench"]
        self.tight = self.process.recorders["tight"]

    def ship_cpu_s(self) -> float:
        return 0.0  # not this process's: the recorder process reports its own at the end

    def close(self) -> dict:
        self.process.close()
        return self.recorder.stats()


def run(seconds: float, recorder_kind: str, segment_ticks: int = SEGMENT_TICKS, settle_ticks: int = 0) -> dict:
    scenario = load_scenario(SCENARIO)
    scenario = dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration_s=seconds))
    spec = f"virtual:telemetry-cost-{os.getpid()}"
    codec = Codec(NODE_ID)
    with tempfile.TemporaryDirectory(prefix="telemetry-cost-") as tmp:
        telemetry = (_OffLoop if recorder_kind == "process" else _InProcess)(Path(tmp) / "cost.rrd")
        recorder = telemetry.recorder
        bus = open_bus(spec, receive_ids=[codec.ids[m] for m in CONSUMES])
        node = ControllerNode(bus, codec, scenario)
        plant = PlantHandle(scenario, spec, True, NODE_ID)
        node.plant_alive = plant.alive
        scheduler = FixedPeriodScheduler(scenario.run.ts_s)
        timer = SegmentTimer(node, recorder, scheduler.stats, plant.before_tick, segment_ticks, settle_ticks)
        cpu0 = telemetry.ship_cpu_s()
        t0 = time.perf_counter()
        try:
            node.enable()
            scheduler.run(timer.tick, stop=node.stop_event)
        finally:
            wall_s = time.perf_counter() - t0
            ship_cpu_s = telemetry.ship_cpu_s() - cpu0
            node.shutdown()
            plant.stop()
            bus.shutdown()
        tight_us = tight_record_us(telemetry.tight, node.task.signals)
        stats = telemetry.close()
    if recorder_kind == "process":
        ship_cpu_s = stats["ship_cpu_s"]
    (tick_off, tick_on), (call_off, call_on) = timer.tick_ns, timer.call_ns
    off_us, on_us = percentile(tick_off, 0.5) / 1e3, percentile(tick_on, 0.5) / 1e3
    call_off_us, call_on_us = percentile(call_off, 0.5) / 1e3, percentile(call_on, 0.5) / 1e3
    return {
        "recorder": recorder_kind,
        "tick_us_off": round(off_us, 3),
        "tick_us_on": round(on_us, 3),
        "tick_delta_us": round(on_us - off_us, 3),
        "telemetry_call_us_off": round(call_off_us, 3),
        "telemetry_call_us_on": round(call_on_us, 3),
        "record_us": round(call_on_us - call_off_us, 3),
        "tick_us_off_p99": round(percentile(tick_off, 0.99) / 1e3, 3),
        "tick_us_on_p99": round(percentile(tick_on, 0.99) / 1e3, 3),
        "tick_p99_delta_us": round((percentile(tick_on, 0.99) - percentile(tick_off, 0.99)) / 1e3, 3),
        "lateness_us_off_p99": round(percentile(timer.late_ns[0], 0.99) / 1e3, 3),
        "lateness_us_on_p99": round(percentile(timer.late_ns[1], 0.99) / 1e3, 3),
        "record_us_tight": round(tight_us, 3),
        "rows_recorded": stats["rows_recorded"],
        "rows_shipped": stats["rows_shipped"],
        "rows_dropped": stats["rows_dropped"],
        "ship_cpu_fraction": round(ship_cpu_s / wall_s, 4),
        "ticks": len(tick_off) + len(tick_on),
        "deadline_misses": node.deadline_misses,
        "seconds": round(wall_s, 3),
        "rate_hz": 1.0 / scenario.run.ts_s,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="paced run length (default 6 s)")
    parser.add_argument("--recorder", choices=("thread", "process"), default="thread",
                        help="the in-process recorder (a shipper thread, the default) or the recorder process")
    parser.add_argument("--segment-ticks", type=int, default=SEGMENT_TICKS,
                        help=f"ticks per on/off segment (default {SEGMENT_TICKS}); long segments (500) with --settle-ticks "
                             "60 keep the shipping of an on segment out of the next off one, for the p99 figures")
    parser.add_argument("--settle-ticks", type=int, default=0, help="ticks left out of the statistics at each segment start")
    args = parser.parse_args(argv)
    print(json.dumps(run(args.seconds, args.recorder, args.segment_ticks, args.settle_ticks)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
