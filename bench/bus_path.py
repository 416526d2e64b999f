"""What the embedded bus path costs per tick against the same tick offline, and where it goes.

The bus tick is `pmsm-bench up`'s embedded real-time tick (hil.session.bench: a `ControllerNode` with
the scenario's controller on a python-can virtual bus, the plant emulator's period run just before
it in the same thread, `hil.engine.loops.FixedPeriodTick`), run back to back without pacing so that
only compute is timed; the offline tick is `hil.engine.sil.run_sil` of the same scenario (the same
controller law and plant model, no bus).  The two alternate in `--rounds` rounds of `--ticks` ticks,
so both see the same machine load.  With `--profile` one more bus run goes under cProfile and its own
time is summed by where it is spent.

Prints one JSON object:
    scenario, ticks, rounds
    bus_tick_us           per round: median µs of one bus tick (plant period + controller tick) on the lean
                          in-process bus (drivers.local_bus: what `up` uses embedded)
    python_can_tick_us    the same on python-can's virtual bus (what `up` used before)
    offline_tick_us       per round: µs per offline tick (run_sil's CPU time / ticks)
    ratio                 median over rounds of bus_tick_us / offline_tick_us (goal ≤ 3); ratio_python_can
    paced_compute_p50_us, paced_compute_p50_us_python_can, paced_offline_compute_p50_us, ratio_paced,
    ratio_paced_python_can
                          (--paced) the same three paced at 1 kHz (FixedPeriodScheduler): p50 of the compute
                          `up` reports (hil.clock.loopstats); the ratios are bus over offline, both paced.  A
                          paced tick starts with cold caches after the wait, so it costs more than a
                          back-to-back one
    breakdown, breakdown_python_can   (--profile) share of the bus tick's own time per part: python-can, queue+locks,
                          codec+E2E (drivers), endpoint/node glue, controller law, plant model, other
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import json
import os
import pstats
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from drivers.bus import open_bus  # noqa: E402
from drivers.protocol import Codec  # noqa: E402
from hil.config.scenario import load_scenario  # noqa: E402
from hil.engine.controller_node import CONSUMES, ControllerNode  # noqa: E402
from hil.clock.scheduler import FixedPeriodScheduler  # noqa: E402
from hil.engine.loops import FixedPeriodTick, run_fixed_period  # noqa: E402
from hil.engine.sil import run_sil  # noqa: E402
from hil.session.bench import PlantHandle  # noqa: E402

SCENARIO = ROOT / "scenarios" / "realtime-10s.toml"
NODE_ID = 1
#: where a function's own time is counted, by the first pattern its file or name matches
PARTS = (
    ("python-can", ("/can/",)),
    ("queue+locks+threads", ("queue.py", "threading.py", "<method 'acquire'", "<method 'release'", "_thread")),
    ("codec+e2e", ("drivers/protocol.py", "drivers/fastcodec.py", "drivers/e2e.py", "drivers/frames.py", "struct")),
    ("endpoint+node glue", ("drivers/", "hil/engine/", "hil/clock/", "plant_emulator/node.py")),
    ("controller law", ("controllers/",)),
    ("plant model", ("plant_emulator/",)),
)


def _scenario(ticks: int):
    scenario = load_scenario(SCENARIO)
    return dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration_s=ticks * scenario.run.ts_s))


def bus_ticks(ticks: int, tag: str, in_process: bool = True) -> list[int]:
    """ns of each bus tick (the embedded plant's period, then the controller node's tick), unpaced; `in_process`:
    the lean in-process bus (drivers.local_bus, what `up` uses), else python-can's virtual bus."""
    scenario = _scenario(ticks)
    spec = f"virtual:bus-path-{os.getpid()}-{tag}"
    codec = Codec(NODE_ID)
    bus = open_bus(spec, receive_ids=[codec.ids[m] for m in CONSUMES], in_process=in_process)
    node = ControllerNode(bus, codec, scenario)
    plant = PlantHandle(scenario, spec, True, NODE_ID, in_process=in_process)
    node.plant_alive = plant.alive
    tick = FixedPeriodTick(node, node.stop_event.is_set)
    before = plant.before_tick
    clock = time.perf_counter_ns
    now = time.perf_counter
    out = [0] * ticks
    try:
        node.enable()
        for k in range(ticks):
            a = clock()
            before(k)
            if not tick(k, now()):
                out = out[:k]
                break
            out[k] = clock() - a
    finally:
        node.shutdown()
        plant.stop()
        bus.shutdown()
    return out


def paced_compute_us(ticks: int, tag: str, in_process: bool = True) -> float:
    """p50 µs of compute per tick as `up` reports it (hil.clock.loopstats: tick start to end, plant period
    included), the same configuration paced at the scenario's period by FixedPeriodScheduler."""
    scenario = _scenario(ticks)
    spec = f"virtual:bus-path-paced-{os.getpid()}-{tag}"
    codec = Codec(NODE_ID)
    bus = open_bus(spec, receive_ids=[codec.ids[m] for m in CONSUMES], in_process=in_process)
    node = ControllerNode(bus, codec, scenario)
    plant = PlantHandle(scenario, spec, True, NODE_ID, in_process=in_process)
    node.plant_alive = plant.alive
    try:
        node.enable()
        summary = run_fixed_period(node, FixedPeriodScheduler(scenario.run.ts_s), node.stop_event, plant.before_tick)
    finally:
        node.shutdown()
        plant.stop()
        bus.shutdown()
    return summary.compute_p50_s * 1e6


def paced_offline_compute_us(ticks: int) -> float:
    """p50 µs of compute per offline tick (run_sil's loop body: measure, control step, trace row, plant period)
    paced at the period by the same scheduler: the paced bus tick's like-for-like reference."""
    from hil.engine.control_task import ControlTask
    from hil.results.trace import TraceBuffer
    from plant_emulator.plant import Plant

    scenario = _scenario(ticks)
    task = ControlTask(scenario)
    plant = Plant(scenario.plant, scenario.run.seed, scenario.faults.frame_loss)
    trace = TraceBuffer(ticks)
    ts = scenario.run.ts_s
    measure, advance, hold, control, snapshot = plant.measure, plant.advance, plant.hold, task.step, task.signals.snapshot

    def tick(k: int, _t_due_s: float) -> bool:
        t = k * ts
        u_alpha, u_beta = control(t, *measure())
        trace.record(k, t, snapshot())
        advance(ts)
        hold(u_alpha, u_beta)
        return True

    return FixedPeriodScheduler(ts).run(tick, n_ticks=ticks).compute_p50_s * 1e6


def offline_tick_us(ticks: int) -> float:
    result = run_sil(_scenario(ticks))
    return result.cpu_s / ticks * 1e6


def breakdown(ticks: int, in_process: bool) -> dict[str, float]:
    profile = cProfile.Profile()
    profile.enable()
    bus_ticks(ticks, f"profile-{in_process}", in_process)
    profile.disable()
    stats = pstats.Stats(profile)
    own = dict.fromkeys([name for name, _ in PARTS] + ["other"], 0.0)
    for (filename, _line, function), (_cc, _nc, tottime, _ct, _callers) in stats.stats.items():
        where = f"{filename} {function}"
        part = next((name for name, patterns in PARTS if any(p in where for p in patterns)), "other")
        own[part] += tottime
    total = sum(own.values()) or 1.0
    return {name: round(t / total, 3) for name, t in own.items()}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=5000, help="ticks per run (default 5000)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating bus/offline rounds (default 3)")
    parser.add_argument("--profile", action="store_true", help="also the bus tick's breakdown under cProfile")
    parser.add_argument("--paced", action="store_true",
                        help="also the compute per tick of runs paced at the period (what `up` reports as compute)")
    args = parser.parse_args(argv)
    bus_us, python_can_us, offline_us, paced_us, paced_pc_us, paced_off_us = [], [], [], [], [], []
    for r in range(args.rounds):
        bus_us.append(statistics.median(bus_ticks(args.ticks, str(r))) / 1e3)
        python_can_us.append(statistics.median(bus_ticks(args.ticks, f"pc-{r}", in_process=False)) / 1e3)
        offline_us.append(offline_tick_us(args.ticks))
        if args.paced:
            paced_us.append(paced_compute_us(args.ticks, str(r)))
            paced_pc_us.append(paced_compute_us(args.ticks, f"pc-{r}", in_process=False))
            paced_off_us.append(paced_offline_compute_us(args.ticks))
    result = {"scenario": str(SCENARIO.relative_to(ROOT)), "ticks": args.ticks, "rounds": args.rounds,
              "bus_tick_us": [round(x, 2) for x in bus_us],
              "python_can_tick_us": [round(x, 2) for x in python_can_us],
              "offline_tick_us": [round(x, 2) for x in offline_us],
              "ratio": round(statistics.median(b / o for b, o in zip(bus_us, offline_us)), 2),
              "ratio_python_can": round(statistics.median(b / o for b, o in zip(python_can_us, offline_us)), 2)}
    if args.paced:
        result["paced_compute_p50_us"] = [round(x, 2) for x in paced_us]
        result["paced_compute_p50_us_python_can"] = [round(x, 2) for x in paced_pc_us]
        result["paced_offline_compute_p50_us"] = [round(x, 2) for x in paced_off_us]
        result["ratio_paced"] = round(statistics.median(b / o for b, o in zip(paced_us, paced_off_us)), 2)
        result["ratio_paced_python_can"] = round(statistics.median(b / o for b, o in zip(paced_pc_us, paced_off_us)), 2)
    if args.profile:
        result["breakdown"] = breakdown(args.ticks, True)
        result["breakdown_python_can"] = breakdown(args.ticks, False)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
