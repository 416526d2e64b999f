"""Run reports: the metrics as an aligned text table and as one JSON object."""

from __future__ import annotations

import json
import math
from typing import Mapping

from hil.results.catalog import METRICS

#: metric -> unit for the text table (hil.results.catalog)
UNITS = {name: spec.unit for name, spec in METRICS.items()}


def _fmt(value) -> str:
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple)):
        return ", ".join(map(str, value)) or "none"
    return str(value)


def table(report: Mapping) -> str:
    """Key/value/unit lines for a terminal."""
    width = max(len(k) for k in report)
    lines = []
    for key, value in report.items():
        if isinstance(value, Mapping):
            continue
        unit = UNITS.get(key, "") if value is not None else ""
        lines.append(f"  {key:<{width}}  {_fmt(value)} {unit}".rstrip())
    return "\n".join(lines)


def to_json(report: Mapping) -> str:
    """One line of JSON; non-finite floats become null (JSON has no NaN)."""

    def clean(v):
        if isinstance(v, float) and not math.isfinite(v):
            return None
        if isinstance(v, Mapping):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    return json.dumps(clean(dict(report)))


def bus_run_report(*, controller: str, metrics: Mapping, ticks: int, controller_rx: Mapping[str, int],
                   plant_rx: Mapping[str, int], tx_errors: int, rx_errors: int, bus: Mapping, state: str,
                   faults: list[str], timing) -> dict:
    """The report of a controller node's run: control metrics, frame counters, final state and faults,
    then `timing_report(timing)`. `frames_lost` counts both directions: the controller's counter gaps
    (SENSORS) plus the plant's (its PLANT_STATUS rx_lost, which includes injected losses)."""
    return {
        "controller": controller,
        **metrics,
        "ticks": ticks,
        "frames_lost": controller_rx["lost"] + plant_rx.get("rx_lost", 0),
        "frames": {
            "controller_rx": dict(controller_rx),
            "plant_rx": dict(plant_rx),
            "send_errors": tx_errors,
            "receive_errors": rx_errors,
            "bus": dict(bus),
        },
        "state": state,
        "faults": list(faults),
        **timing_report(timing),
    }


def timing_report(summary) -> dict:
    """Loop timing of a real-time run from its hil.clock.loopstats.LoopSummary (None: a lockstep run,
    which has no deadlines: 0 misses, no lateness)."""
    if summary is None:
        return {"deadline_misses": 0, "lateness_p99_us": None, "lateness_max_us": None}
    return {
        "timing": summary.to_dict(),
        "deadline_misses": summary.deadline_misses,
        "lateness_p50_us": summary.lateness_p50_s * 1e6,
        "lateness_p99_us": summary.lateness_p99_s * 1e6,
        "lateness_max_us": summary.lateness_max_s * 1e6,
    }
