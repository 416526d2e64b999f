"""A run's report as its recording carries it: the verdict, every bound it was judged by, every metric.

`report_document(report)` is the markdown the Rerun viewer shows under `report/summary`; `report_scalars(report)`
the report's top-level numbers (metrics, counts) that go under `report/metrics/<name>` as static scalars, so a
recording opened without its report.json still says how the run was judged and what it measured;
`recorded_report(report)` both, as hil.telemetry.run.RunTelemetry.log_report takes them.
"""

from __future__ import annotations

import math
from typing import Mapping

from hil.results.catalog import METRICS
from hil.results.verdict import CRITERIA


def _value(value) -> str:
    if value is None:
        return "n/a (undefined for this run)"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def report_scalars(report: Mapping) -> dict[str, float]:
    """Every top-level number of the report (bools excluded; NaN where a metric is undefined, None → NaN)."""
    out = {}
    for key, value in report.items():
        if isinstance(value, bool):
            continue
        if isinstance(value, (int, float)):
            out[key] = float(value)
        elif value is None and key in METRICS:
            out[key] = math.nan
    return out


def report_document(report: Mapping) -> str:
    """Markdown: the verdict line, faults and failures, the criteria table (criterion, bound, the metric it reads
    and its value) and the metrics table (name, value, unit)."""
    lines = [f"# {report.get('controller', 'run')} on {report.get('scenario', '?')}: **{report.get('verdict', '?')}**", ""]
    for title, key in (("Faults", "faults"), ("Failures", "failures"), ("Incomplete", "incomplete")):
        items = report.get(key) or []
        if items:
            lines += [f"## {title}", *(f"- {item}" for item in items), ""]
    criteria = report.get("criteria") or {}
    if criteria:
        lines += ["## Criteria", "| criterion | bound | metric | value |", "|---|---|---|---|"]
        for key, bound in criteria.items():
            metric = CRITERIA.get(key, "")
            lines.append(f"| {key} | {_value(bound)} | {metric} | {_value(report.get(metric)) if metric else ''} |")
        lines.append("")
    lines += ["## Metrics", "| metric | value | unit |", "|---|---|---|"]
    for key in report_scalars(report):
        unit = METRICS[key].unit if key in METRICS else ""
        lines.append(f"| {key} | {_value(report[key])} | {unit} |")
    return "\n".join(lines) + "\n"


def recorded_report(report: Mapping) -> tuple[str, dict[str, float]]:
    """(report_document, report_scalars) of a report: what hil.telemetry.run.RunTelemetry.log_report takes."""
    return report_document(report), report_scalars(report)
