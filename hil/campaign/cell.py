"""One campaign cell, as a worker runs it: resolve the scenario, run it, keep only its metrics.

`run_cell(task)` never raises for a failing cell: an exception becomes status "error" with its
message, so one bad cell is one row, not a dead campaign.  The traces of the run are dropped as
soon as the metrics are computed, so a worker holds at most one cell's traces at a time.

Every row carries `controller_info` (CONTROLLER_COLUMN): the report's controller_info (name, version, the
building blocks used, the complete gains) as compact JSON, so a cell can be reproduced from its row alone
(null when the cell's scenario did not resolve).

Status of a row: "ok" (ran, met the base scenario's [criteria]), "failed" (ran, missed a
criterion: listed in `error`), "tripped" (the plant tripped or a safety fault latched: listed in
`error`), "error" (the cell raised, or its worker died: the reason in `error`, metrics null).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from hil.results.truth import TRUTH_KEYS

STATUSES = ("ok", "failed", "tripped", "error")
#: metric columns of a row and their Parquet type ("float" | "int" | "bool"), in column order
METRIC_TYPES: dict[str, str] = {
    "rmse_speed": "float", "mean_abs_speed_error": "float", "final_abs_speed_error": "float",
    "settling_time": "float", "overshoot": "float", "rmse_speed_est": "float", "max_e1_over_w1": "float",
    "peak_abs_u": "float",
    "saturated_fraction": "float", "frames_lost": "int",
    **{key: ("bool" if key == "tripped" else "float") for key in TRUTH_KEYS},
    "passed": "bool",
}
METRICS = tuple(METRIC_TYPES)
#: timing columns: measured, so never part of a comparison of results
TIMING_COLUMNS = ("wall_s", "cpu_s")
#: the column with the controller that ran: its report's controller_info as compact JSON
CONTROLLER_COLUMN = "controller_info"


@dataclass(frozen=True)
class CellTask:
    """What a worker needs to run one cell: the base scenario's data and path, the cell's overrides."""

    index: int
    cell_id: str
    base_path: str
    base_data: Mapping[str, Any]
    overrides: tuple[tuple[str, Any], ...]
    lockstep: bool


def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _outcome(report: Mapping[str, Any]) -> dict[str, Any]:
    """status, error and the METRICS of a run's report (hil.engine.sil metrics or an `up` report)."""
    faults = list(report.get("faults") or ())
    failures = list(report.get("failures") or ())
    status = "tripped" if faults else "failed" if failures else "ok"
    row: dict[str, Any] = {"status": status, "error": "; ".join(faults + failures) or None}
    for key in METRICS:
        row[key] = _clean(report.get(key))
    row["passed"] = status == "ok"
    row["tripped"] = bool(faults)
    return row


def _run_offline(scenario) -> dict[str, Any]:
    from hil.engine.sil import run_sil
    from hil.results.truth import scenario_truth_metrics
    from hil.results.verdict import judge

    result = run_sil(scenario)
    metrics = result.metrics
    metrics.update(scenario_truth_metrics(scenario, result.traces, bool(metrics["faults"])))
    metrics["failures"] = judge(scenario, {"controller": result.controller, **metrics})[1]
    return metrics


def _run_lockstep(scenario, cell_id: str) -> dict[str, Any]:
    from hil.session.bench import run_bench

    with tempfile.TemporaryDirectory(prefix="pmsm-cell-") as out:
        run = run_bench(scenario, f"virtual:campaign-{cell_id}-{os.getpid()}", True, Path(out), progress=False)
    if run.died:
        raise RuntimeError(run.died)
    return run.report


def controller_column(scenario) -> str:
    """CONTROLLER_COLUMN of a cell that runs `scenario`: its controller's controller_info, compact JSON."""
    from hil.config.controllers import controller_info

    name = scenario.run.controller
    return json.dumps(controller_info(name, scenario.gains[name]), separators=(",", ":"), allow_nan=False)


def run_cell(task: CellTask) -> dict[str, Any]:
    """The result of one cell: status, error, every METRICS key, CONTROLLER_COLUMN, wall_s and cpu_s."""
    from hil.config.scenario import resolve_scenario

    wall0, cpu0 = time.perf_counter(), time.process_time()
    controller = None
    try:
        scenario = resolve_scenario(task.base_data, task.base_path, dict(task.overrides), origin="campaign cell")
        controller = controller_column(scenario)
        report = _run_lockstep(scenario, task.cell_id) if task.lockstep else _run_offline(scenario)
        row = _outcome(report)
    except Exception as exc:  # a failing cell is a row, never a dead campaign
        row = {"status": "error", "error": f"{type(exc).__name__}: {exc}", **dict.fromkeys(METRICS)}
    row[CONTROLLER_COLUMN] = controller
    row["wall_s"] = time.perf_counter() - wall0
    row["cpu_s"] = time.process_time() - cpu0
    return row


def lost_cell(reason: str) -> dict[str, Any]:
    """The row of a cell the engine could not run (its worker died): status "error", no metrics, no timing."""
    return {"status": "error", "error": reason, **dict.fromkeys(METRICS), CONTROLLER_COLUMN: None, "wall_s": None,
            "cpu_s": None}
