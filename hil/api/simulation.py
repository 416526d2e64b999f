"""Load a scenario and simulate it offline from Python: what `pmsm-bench simulate` does, as objects.

`simulate` runs hil.session.simulation.simulate_runs — the code `pmsm-bench simulate` runs — for one controller: without
`out` nothing is written (the trace stays in memory, no recording); with `out` the folder is the one
`pmsm-bench simulate --out` makes (report.json, trace.arrows, recording.rrd, scenario.toml), which
`hil.open_run` opens.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa

from hil.api.tables import to_pandas
from hil.config import scenario as scenario_config

#: how errors caused by an API override name it (`--set` on the command line)
ORIGIN = "overrides"


def load_scenario(scenario: str | Path, overrides: Mapping[str, object] | None = None, *,
                  duration: float | None = None) -> scenario_config.Scenario:
    """The validated hil.config.scenario.Scenario of a scenario file or built-in scenario name ("speed-step"),
    with `overrides` (dotted key → value, as `--set KEY=VALUE`) and `duration` [s] (`run.duration`) applied.
    ConfigError naming the key when a value is bad."""
    changes = dict(overrides or {})
    if duration is not None:
        changes["run.duration"] = duration
    return scenario_config.load_scenario(scenario, changes, origin=ORIGIN)


@dataclass(frozen=True)
class SimulationResult:
    """One controller's offline run.

    `report`: the dict `pmsm-bench simulate` writes to report.json (metrics, criteria, verdict, `passed`);
    `trace`: the per-tick trace as a pyarrow.Table (column `t` [s], the controller's signals, the plant's truth);
    `folder`: the run folder (None for an in-memory run)."""

    report: dict
    trace: pa.Table
    folder: Path | None

    @property
    def passed(self) -> bool:
        """Whether the run met its [criteria] without a fault."""
        return self.report["passed"]

    def to_pandas(self):
        """The trace as a pandas.DataFrame (needs the extra: pip install 'pmsm-bench[pandas]')."""
        return to_pandas(self.trace)


def simulate(scenario: str | Path | scenario_config.Scenario, controller: str | None = None, *,
             out: str | Path | None = None, duration: float | None = None,
             overrides: Mapping[str, object] | None = None, record: bool = True) -> SimulationResult:
    """Run `scenario` (a file, a built-in name, or a Scenario from load_scenario) offline with `controller`
    (default: the scenario's [run] controller; a built-in, a preset, an installed plug-in or package.module:Class)
    and judge it, as `pmsm-bench simulate` does; returns a SimulationResult.

    `duration` [s] and `overrides` (dotted key → value) change the scenario as `--set` does (a Scenario is
    read again from its file with its own overrides and these on top).  `out`: write the run folder there,
    with the Rerun recording unless `record=False`; without `out` nothing is written.  One controller a call:
    a scenario's `run.compare` is not followed (call simulate per controller and compare the reports).
    ConfigError naming the problem for bad input (hil.errors)."""
    from hil.session.simulation import simulate_runs
    from hil.results.trace import read_trace
    from hil.session.outputs import run_dir
    from hil.telemetry.sink import parse_sink_spec

    if isinstance(scenario, scenario_config.Scenario):
        if duration is not None or overrides:
            controller = controller or scenario.run.controller
            scenario = load_scenario(scenario.path, {**scenario.overrides, **(overrides or {})}, duration=duration)
    else:
        scenario = load_scenario(scenario, overrides, duration=duration)
    if controller:
        scenario = scenario.with_controller(controller)
    names = (scenario.run.controller,)
    if out is None:
        run = simulate_runs(scenario, names, False, None, parse_sink_spec("off"), progress=False)
        return SimulationResult(run.report, pa.table(dict(run.traces[names[0]])), None)
    rerun = parse_sink_spec("save" if record else "off")
    with run_dir(out, scenario, names[0]) as folder:
        run = simulate_runs(scenario, names, False, folder, rerun, progress=False)
    return SimulationResult(run.report, pa.table(read_trace(folder / run.report["trace"])), folder)
