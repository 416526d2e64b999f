"""`pmsm-bench controller SCENARIO`: the controller node alone — the bench daemon of a bench PC.

It starts DISABLED (zero-voltage answers) unless `--enable`, and is steered with
`pmsm-bench enable | disable | clear | set speed` from any host on the bus.  It runs the scenario's
duration, or until SIGINT/SIGTERM with `--forever`, then sends a zero-voltage frame and a final
status, prints its report and exits: 0 clean stop (also on SIGTERM: a daemon's normal end),
2 bad input, 3 ended by a latched fault with `--stop-on-fault`.
"""

from __future__ import annotations

import argparse
import signal
import sys

from hil.telemetry.sink import add_rerun_argument
from hil.config.scenario import CONTROLLERS, load_scenario
from hil.session.outputs import out_dir_for

DEFAULT_BUS = "socketcan:vcan0"


def add_controller_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file (controller, gains, set-point profile, ts, mode)")
    p.add_argument("--bus", default=DEFAULT_BUS, help=f"bus spec (default {DEFAULT_BUS})")
    p.add_argument("--node-id", type=int, default=1, help="bench node id (default 1)")
    p.add_argument("--controller", choices=CONTROLLERS, help="override [run] controller")
    p.add_argument("--enable", action="store_true", help="start RUNNING instead of DISABLED")
    p.add_argument("--forever", action="store_true", help="run until SIGINT/SIGTERM (metrics cover the first duration)")
    p.add_argument("--stop-on-fault", action="store_true", help="end the run when a fault latches (exit 3)")
    p.add_argument("--out", help="directory for report.json and the recording")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    add_rerun_argument(p, default="off")


def run_controller(args: argparse.Namespace) -> int:
    from drivers.bus import open_bus
    from drivers.protocol import Codec, NodeState
    from hil.engine.controller_node import CONSUMES, ControllerNode
    from hil.engine.loops import run_fixed_period, run_lockstep
    from hil.results.report import table, to_json
    from hil.telemetry.run import RunTelemetry
    from hil.clock.scheduler import FixedPeriodScheduler

    scenario = load_scenario(args.scenario)
    if args.controller:
        scenario = scenario.with_controller(args.controller)
    codec = Codec(args.node_id)
    out_dir = out_dir_for(args.out, scenario, "controller")
    bus = open_bus(args.bus, receive_ids=[codec.ids[m] for m in CONSUMES])
    out_dir.mkdir(parents=True, exist_ok=True)
    telemetry = RunTelemetry(args.rerun, out_dir)
    node = ControllerNode(bus, codec, scenario, peer_timeout_s=float("inf"), stop_on_fault=args.stop_on_fault,
                          forever=args.forever, recorder=telemetry.recorder())
    previous = {s: signal.signal(s, lambda *_: node.stop_event.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    print(f"pmsm-bench controller: {scenario.run.controller} on {args.bus}, node {args.node_id}, "
          f"{scenario.run.mode}, ts {scenario.run.ts_s * 1e3:g} ms", file=sys.stderr)
    try:
        if args.enable:
            node.enable()
        if scenario.run.mode == "lockstep":
            run_lockstep(node, node.stop_event.is_set)
        else:
            run_fixed_period(node, FixedPeriodScheduler(scenario.run.ts_s), node.stop_event)
    finally:
        node.shutdown()
        bus.shutdown()
        telemetry.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    report = node.report()
    (out_dir / "report.json").write_text(to_json(report) + "\n")
    print(to_json(report) if args.json else table(report))
    return 3 if args.stop_on_fault and node.state is NodeState.FAULT else 0
