"""`pmsm-bench up SCENARIO`: the whole bench — plant emulator and controller node on one bus (hil.session.bench).

Exit status: 0 the run passed its [criteria]; 1 it ran but failed them; 2 bad input (nothing was
started); 3 a safety fault latched during the run (listed in `faults`; the bench answered with
zero voltage until cleared) or a process died (the message names which);
128 + signal number when interrupted by SIGINT/SIGTERM (zero voltage sent, report printed).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from hil.config.overrides import SET_HELP, parse_assignments
from hil.config.scenario import CONTROLLERS, MODES, Scenario, load_scenario
from hil.errors import ConfigError
from hil.telemetry.sink import add_rerun_argument


def add_up_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/speed-step.toml")
    p.add_argument("--bus", help="bus spec: socketcan:vcan0, socketcan:can0@1000000, virtual:NAME, pcan:PCAN_USBBUS1@500000 "
                                 "(default: vcan0 if present or creatable, else the embedded virtual-bus fallback)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help=SET_HELP)
    p.add_argument("--mode", choices=MODES, help="override [run] mode")
    p.add_argument("--controller", choices=CONTROLLERS, help="override [run] controller")
    p.add_argument("--duration", type=float, help="override [run] duration [s]")
    p.add_argument("--node-id", type=int, default=1, help="bench node id on the bus (frame ID = node_id << 5 | cmd)")
    p.add_argument("--out", help="directory for report.json (default runs/<scenario>-<time>)")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")
    p.add_argument("--figures", action="store_true", help="also write the static PNG figure set under <out>/figures/")
    add_rerun_argument(p, default="save")


def _override(scenario: Scenario, args: argparse.Namespace) -> Scenario:
    run = scenario.run
    if args.duration is not None:
        if not args.duration > 10 * run.ts_s:
            raise ConfigError("--duration", f"must be > 10 periods ({10 * run.ts_s} s), got {args.duration}")
        run = dataclasses.replace(run, duration_s=args.duration)
    if args.mode:
        run = dataclasses.replace(run, mode=args.mode)
    scenario = dataclasses.replace(scenario, run=run)
    return scenario.with_controller(args.controller) if args.controller else scenario


def run_up(args: argparse.Namespace) -> int:
    from hil.results.report import table, to_json
    from hil.results.verdict import EXIT_FAILED, EXIT_FAULT
    from hil.session.bench import choose_bus, run_bench
    from hil.session.outputs import out_dir_for

    scenario = _override(load_scenario(args.scenario, parse_assignments(args.set)), args)
    spec, embedded, note = choose_bus(args.bus)
    print(f"pmsm-bench up: {note}", file=sys.stderr)
    out_dir = out_dir_for(args.out, scenario, scenario.run.controller)
    run = run_bench(scenario, spec, embedded, out_dir, node_id=args.node_id, rerun=args.rerun,
                    progress=not args.no_progress, figures=args.figures)
    report = run.report
    if args.json:
        print(to_json(report))
    else:
        print(f"{report['controller']} on {scenario.path} over {spec} ({scenario.run.mode}): "
              f"{'PASS' if report['passed'] else 'FAIL'}  (report: {out_dir / 'report.json'})")
        print(table(report))
    if run.died:
        print(f"pmsm-bench up: error: {run.died}", file=sys.stderr)
    if run.interrupted:
        return 128 + run.interrupted[0]
    if run.died or report["faults"]:
        return EXIT_FAULT
    return 0 if report["passed"] else EXIT_FAILED
