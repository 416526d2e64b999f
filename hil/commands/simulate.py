"""`pmsm-bench simulate SCENARIO`: offline SIL run of one scenario (or both controllers with --compare).

Writes `<out>/report.json` and, unless `--rerun off`, the recording `<out>/recording.rrd` (default
out: runs/<scenario>-<controller>-<time>); `--figures` adds the static PNG panel set under
`<out>/figures/`.  Exit status as for `up`: 0 passed the [criteria], 1 failed them, 2 bad input,
3 the plant tripped (over-current, over-speed, non-finite state: listed in `faults`).
"""

from __future__ import annotations

import argparse
import sys

from hil.telemetry.sink import add_rerun_argument
from hil.results.report import table, to_json
from hil.results.truth import scenario_truth_metrics
from hil.config.overrides import SET_HELP, parse_assignments
from hil.config.scenario import CONTROLLERS, load_scenario
from hil.engine.sil import run_sil
from hil.session.outputs import out_dir_for
from hil.results.verdict import EXIT_FAILED, EXIT_FAULT, evaluate


def add_simulate_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/speed-step.toml")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help=SET_HELP)
    p.add_argument("--controller", choices=CONTROLLERS, help="override [run] controller")
    p.add_argument("--compare", action="store_true", help="run both controllers on the same scenario, side by side")
    p.add_argument("--json", action="store_true", help="print the report as one JSON object")
    p.add_argument("--out", help="directory for report.json, recording.rrd, figures/ (default runs/<scenario>-<time>)")
    p.add_argument("--figures", action="store_true", help="also write the static PNG figure set")
    add_rerun_argument(p, default="save")


def run_simulate(args: argparse.Namespace) -> int:
    from hil.results.comparison import comparison_table
    from hil.telemetry.run import RunTelemetry

    scenario = load_scenario(args.scenario, parse_assignments(args.set))
    if args.controller:
        scenario = scenario.with_controller(args.controller)
    compare = args.compare or scenario.compare
    names = CONTROLLERS if compare else (scenario.run.controller,)
    out_dir = out_dir_for(args.out, scenario, "compare" if compare else names[0])
    out_dir.mkdir(parents=True, exist_ok=True)
    prefixes = names if compare else ("",)
    reports, traces = [], {}
    with RunTelemetry(args.rerun, out_dir, prefixes) as telemetry:
        telemetry.log_machine(scenario.plant.nominal, scenario.plant.true_pars)
        for name, prefix in zip(names, prefixes):
            result = run_sil(scenario, name, recorder=telemetry.recorder(prefix))
            result.metrics.update(scenario_truth_metrics(scenario, result.traces, bool(result.metrics["faults"])))
            traces[name] = result.traces
            failures = evaluate(scenario.criteria, {"controller": name, **result.metrics})
            reports.append({"controller": name, "scenario": scenario.path, **result.metrics,
                            "sim_s_per_cpu_s": scenario.run.duration_s / max(result.cpu_s, 1e-9),
                            "failures": failures, "passed": not failures and not result.metrics["faults"]})
    recording = telemetry.path
    summary = reports[0] if len(reports) == 1 else {"runs": reports, "passed": all(r["passed"] for r in reports)}
    summary["recording"] = str(recording) if recording else None
    if args.figures:
        from hil.telemetry.figures import run_from_columns, write_figures

        runs = {name: run_from_columns(cols) for name, cols in traces.items()}
        summary["figures"] = [str(p) for p in write_figures(runs, out_dir / "figures")]
    (out_dir / "report.json").write_text(to_json(summary) + "\n")
    if args.json:
        print(to_json(summary))
    else:
        for report in reports:
            print(f"{report['controller']} on {scenario.path}: {'PASS' if report['passed'] else 'FAIL'}")
            print(table(report))
        if compare:
            print(comparison_table({r["controller"]: r for r in reports}, title=scenario.path))
        print(f"report: {out_dir / 'report.json'}" + (f"   recording: {recording}" if recording else ""))
    sys.stdout.flush()
    if any(r["faults"] for r in reports):
        return EXIT_FAULT
    return 0 if all(r["passed"] for r in reports) else EXIT_FAILED
