"""`pmsm-bench simulate SCENARIO`: offline SIL run of one scenario (or both controllers with --compare)."""

from __future__ import annotations

import argparse
import sys

from hil.report import table, to_json
from hil.scenario import CONTROLLERS, load_scenario
from hil.sil import run_sil
from hil.verdict import evaluate


def add_simulate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/speed-step.toml")
    p.add_argument("--controller", choices=CONTROLLERS, help="override [run] controller")
    p.add_argument("--compare", action="store_true", help="run both controllers on the same scenario")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")


def run_simulate(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if args.controller:
        scenario = scenario.with_controller(args.controller)
    names = CONTROLLERS if (args.compare or scenario.compare) else (scenario.run.controller,)
    reports = []
    for name in names:
        result = run_sil(scenario, name)
        failures = evaluate(scenario.criteria, {"controller": name, **result.metrics})
        report = {"controller": name, "scenario": scenario.path, **result.metrics,
                  "sim_s_per_cpu_s": scenario.run.duration_s / max(result.cpu_s, 1e-9),
                  "failures": failures, "passed": not failures}
        reports.append(report)
    if args.json:
        print(to_json(reports[0] if len(reports) == 1 else {"runs": reports}))
    else:
        for report in reports:
            print(f"{report['controller']} on {scenario.path}: {'PASS' if report['passed'] else 'FAIL'}")
            print(table(report))
    sys.stdout.flush()
    return 0 if all(r["passed"] for r in reports) else 1
