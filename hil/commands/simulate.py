"""`pmsm-bench simulate SCENARIO`: offline SIL run of one scenario, or a comparison with --compare.

`--compare` runs the two shipped controllers (COMPARED: backstepping and cascade-pi) on the same scenario;
`--compare a,b,c` any list of controllers (built-ins, presets, plug-ins).  Writes `<out>/report.json`, the per-tick
trace `<out>/trace.arrows` (`trace-<controller>.arrows` with --compare; hil.results.trace.read_trace reads it)
and, unless `--rerun off`, the recording `<out>/recording.rrd` (default out: runs/<scenario>-<controller>-<time>);
`--figures` adds the static PNG panel set under `<out>/figures/`.  Exit status of one run as for `up`: 0
passed the [criteria], 1 failed them, 2 bad input, 3 the plant tripped (over-current, over-speed, non-finite
state: listed in `faults`).  A comparison's exit says whether its runs ran — 0 when every run ran to its end
or to its trip, the verdicts being the comparison's result (in the table and the report) — and 2 for bad
input; a preset that fails or trips by design does not fail the comparison.
"""

from __future__ import annotations

import argparse
import sys

from hil.commands import options, status
from hil.errors import ConfigError
from hil.results.report import table, to_json
from hil.results.trace import TRACE_NAME
from hil.results.truth import scenario_truth_metrics
from hil.config.controllers import controller_identity, controller_notes, entry
from hil.config.scenario import CONTROLLERS, load_scenario
from hil.engine.sil import run_sil
from hil.session.outputs import run_dir, write_report
from hil.session.progress import Progress
from hil.results.verdict import judge, verdict


#: what a bare --compare compares: the two shipped controllers
COMPARED = ("backstepping", "cascade-pi")


def add_simulate_arguments(p: argparse.ArgumentParser) -> None:
    options.add_scenario(p)
    options.add_controller(p)
    options.add_set(p)
    p.add_argument("--compare", nargs="?", const=",".join(COMPARED), metavar="A,B,…",
                   help=f"run controllers side by side on the same scenario (bare: {' and '.join(COMPARED)}; "
                        f"or a list: built-ins {', '.join(CONTROLLERS)}, installed plug-ins, package.module:Class)")
    options.add_json(p)
    options.add_out(p, "report.json, recording.rrd, figures/")
    p.add_argument("--figures", action="store_true", help="also write the static PNG figure set")
    options.add_rerun(p, default="save")
    options.add_no_progress(p)


def compared_controllers(text: str) -> tuple[str, ...]:
    """The controllers of `--compare A,B,…` (built-ins, installed plug-ins, package.module:Class), each once, at least
    two; ConfigError naming --compare otherwise."""
    names = tuple(dict.fromkeys(name.strip() for name in text.split(",") if name.strip()))
    for name in names:
        entry(name, "--compare")  # a built-in, an installed plug-in or package.module:Class, else ConfigError
    if len(names) < 2:
        raise ConfigError("--compare", f"needs two controllers or more, got {text!r}",
                          f"e.g. --compare {','.join(COMPARED)}")
    return names


def run_simulate(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, options.overrides(args))
    compare = args.compare is not None or scenario.compare
    if args.controller and compare:
        where = "--compare" if args.compare is not None else f"{scenario.path}: run.compare = true"
        raise ConfigError("--controller", f"{where} runs the compared controllers",
                          "drop --controller, or run without --compare")
    if args.controller:
        scenario = scenario.with_controller(args.controller)
    names = compared_controllers(args.compare or ",".join(COMPARED)) if compare else (scenario.run.controller,)
    if compare:
        for name in names:  # a plug-in's gains come from its [controller.<name>] table
            scenario = scenario.with_controller(name)
    with run_dir(args.out, scenario, "compare" if compare else names[0]) as out_dir:
        return _simulate(args, scenario, names, compare, out_dir)


def _run_sil_with_progress(scenario, name: str, recorder, progress: bool, trace_path=None):
    """run_sil, with a progress line (simulated time of the duration, the controller) once it has taken 2 s;
    the per-tick trace streamed to `trace_path`."""
    ticks = [0]
    duration_s, ts_s = scenario.run.duration_s, scenario.run.ts_s

    def line() -> str:
        return f"  {name}: t = {ticks[0] * ts_s:6.2f} / {duration_s:.2f} s simulated"

    def at(done: int) -> None:
        ticks[0] = done

    with Progress(line, progress):
        return run_sil(scenario, name, recorder=recorder, on_chunk=at, trace_path=trace_path)


def _simulate(args: argparse.Namespace, scenario, names: tuple[str, ...], compare: bool, out_dir) -> int:
    from hil.results.comparison import TRUTH_COLUMNS, comparison_table
    from hil.telemetry.run import RunTelemetry

    prefixes = names if compare else ("",)
    reports, traces = [], {}
    with RunTelemetry(args.rerun, out_dir, prefixes) as telemetry:
        telemetry.log_machine(scenario.plant.nominal, scenario.plant.true_pars)
        for name, prefix in zip(names, prefixes):
            trace_path = out_dir / (f"trace-{name}.arrows" if compare else TRACE_NAME)
            result = _run_sil_with_progress(scenario, name, telemetry.recorder(prefix), not args.no_progress, trace_path)
            result.metrics.update(scenario_truth_metrics(scenario, result.traces, bool(result.metrics["faults"])))
            traces[name] = result.traces
            criteria, failures = judge(scenario, {"controller": name, **result.metrics})
            reports.append({"controller": name, "controller_info": controller_identity(name), "scenario": scenario.path,
                            "overrides": dict(scenario.overrides),
                            "notes": list(controller_notes(name, scenario.gains[name])), **result.metrics,
                            "trace": trace_path.name, "sim_s_per_cpu_s": scenario.run.duration_s / max(result.cpu_s, 1e-9),
                            "sil_path": result.sil_path,
                            "criteria": criteria, "failures": failures, "verdict": verdict(failures, result.metrics["faults"], False),
                            "passed": not failures and not result.metrics["faults"]})
    recording = telemetry.path
    summary = reports[0] if len(reports) == 1 else {"runs": reports, "passed": all(r["passed"] for r in reports)}
    summary["recording"] = str(recording) if recording else None
    if args.figures:
        from hil.telemetry.figures import run_from_columns, write_figures

        runs = {name: run_from_columns(cols) for name, cols in traces.items()}
        summary["figures"] = [str(p) for p in write_figures(runs, out_dir / "figures")]
    write_report(out_dir, summary)
    if args.json:
        print(to_json(summary))
    else:
        for report in reports:
            print(f"{report['controller']} on {scenario.path}: {report['verdict']}")
            print(table(report))
        if compare:
            print(comparison_table({r["controller"]: r for r in reports}, title=scenario.path))
            print(comparison_table({r["controller"]: r for r in reports}, title="plant truth", columns=TRUTH_COLUMNS))
        print(f"report: {out_dir / 'report.json'}" + (f"   recording: {recording}" if recording else ""))
    sys.stdout.flush()
    if compare:
        return status.PASSED
    if any(r["faults"] for r in reports):
        return status.FAULT
    return status.PASSED if all(r["passed"] for r in reports) else status.FAILED
