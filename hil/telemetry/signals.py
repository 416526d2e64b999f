"""The telemetry signal table: entity path, unit and meaning of every signal the bench records.

Single source of truth for the recorder (`hil.telemetry.recorder`), the dashboard blueprint
(`hil.telemetry.dashboard`), the static figures (`hil.telemetry.figures`) and docs/telemetry.md (generated from
`markdown_table()`; a test keeps the two identical).

Entity paths are relative to the recorder's prefix: with prefix ``backstepping`` the measured
speed is ``/backstepping/speed/omega_m``; with no prefix it is ``/speed/omega_m``.  Every time
series is on the ``bench_time`` duration timeline (seconds since the start of the run).
Paths are stable: renaming one breaks saved recordings' dashboards.
"""

from __future__ import annotations

from dataclasses import dataclass

import controllers.signals as controller_signals
from plant_emulator.plant import TRUTH_SIGNALS

#: the one timeline every time series is logged on (Rerun duration timeline)
TIMELINE = "bench_time"


@dataclass(frozen=True)
class Signal:
    """One scalar time series: `name` is the source attribute/column, `path` the entity path."""

    name: str
    path: str
    unit: str
    meaning: str


def _group(*rows: tuple[str, str, str, str]) -> tuple[Signal, ...]:
    return tuple(Signal(*row) for row in rows)


#: entity path of each controller signal (name, unit and meaning: controllers.signals, the one table)
CONTROLLER_PATHS = {
    "omega_m_ref": "speed/omega_m_ref",
    "omega_m": "speed/omega_m",
    "omega_m_meas": "speed/omega_m_meas",
    "eta_1": "speed/eta_1",
    "eta_2": "current/eta_2",
    "i_d": "current/i_d",
    "i_q": "current/i_q",
    "i_d_ref": "current/i_d_ref",
    "i_q_ref": "current/i_q_ref",
    "alpha_hat_1": "filter/alpha_hat_1",
    "e_1": "filter/e_1",
    "w_1": "filter/w_1",
    "theta_hat_1": "adaptive/theta_hat_1",
    "theta_hat_2": "adaptive/theta_hat_2",
    "epsilon": "adaptive/epsilon",
    "u_d": "voltage/u_d",
    "u_q": "voltage/u_q",
    "u_abs": "voltage/u_abs",
    "u_max": "voltage/u_max",
    "sat_voltage": "saturation/voltage",
    "sat_current": "saturation/current",
}
OBSERVER_PATHS = {
    "d_hat_1": "observer/d_hat_1",
    "d_hat_2": "observer/d_hat_2",
}


def _with_paths(specs, paths: dict[str, str]) -> tuple[Signal, ...]:
    return tuple(Signal(s.name, paths[s.name], s.unit, s.meaning) for s in specs)


#: the controller's `signals.snapshot()` per tick, first part (the FOC contract)
CONTROLLER = _with_paths(controller_signals.CONTRACT, CONTROLLER_PATHS)
#: the rest of `signals.snapshot()` (disturbance observers; NaN when off)
OBSERVER = _with_paths(controller_signals.EXTRA, OBSERVER_PATHS)

#: computed by the recorder from CONTROLLER columns (name = "-" + source name)
DERIVED = _group(
    ("-w_1", "filter/minus_w_1", "A", "lower barrier −w_1, drawn with e_1 and w_1"),
)

#: loop timing, a tuple in this order per tick (`record_controller(..., loop=...)`)
LOOP = _group(
    ("wake_lateness_s", "loop/wake_lateness", "s", "wake-up time minus deadline of the tick"),
    ("compute_s", "loop/compute_time", "s", "time from wake-up to the VOLTAGE frame sent"),
    ("overruns", "loop/overruns", "count", "ticks missed so far (cumulative)"),
)

#: bus counters, a tuple in this order per tick (`record_controller(..., bus=...)`)
BUS = _group(
    ("frames_tx", "bus/frames_tx", "count", "frames sent by this node (cumulative)"),
    ("frames_rx", "bus/frames_rx", "count", "frames received by this node (cumulative)"),
    ("crc_errors", "bus/crc_errors", "count", "frames rejected for CRC/counter errors (cumulative)"),
    ("frames_dropped", "bus/frames_dropped", "count", "frames lost: sequence gaps and send failures (cumulative)"),
    ("bus_load", "bus/load", "1", "bus load: busy time / wall time over the last window (0…1)"),
)

#: plant truth, a tuple in this order per tick (`record_plant(t_s, row)`)
#: path, unit and meaning of each plant-truth signal; the row order is plant_emulator.plant.TRUTH_SIGNALS
PLANT_PATHS = {
    "omega_m_true": ("plant/omega_m", "rad/s", "true mechanical speed of the emulated machine"),
    "i_d_true": ("plant/i_d", "A", "true d-axis current"),
    "i_q_true": ("plant/i_q", "A", "true q-axis current"),
    "tau_load": ("plant/tau_load", "N·m", "true load torque applied to the shaft"),
    "tau_e": ("plant/tau_e", "N·m", "electromagnetic torque of the emulated machine"),
    "omega_L_true": ("plant/omega_L", "rad/s", "true speed of the load side ([plant.shaft]; omega_m on a rigid shaft)"),
}
PLANT = tuple(Signal(name, *PLANT_PATHS[name]) for name in TRUTH_SIGNALS)

#: every time series, in table order
TIME_SERIES = CONTROLLER + OBSERVER + DERIVED + LOOP + BUS + PLANT

#: text events (controller state changes, faults): Rerun TextLog on the bench_time timeline
EVENTS_PATH = "events"
#: static machine data: one Scalars entity per PmsmPars field, under params/<kind>/<field>
PARAMS_PATH = "params"
#: static markdown table comparing nominal and true machine data
PARAMS_TABLE_PATH = "params/table"

#: the run's report: a static markdown document (verdict, criteria, metrics) and one static scalar per number
REPORT_SUMMARY_PATH = "report/summary"
REPORT_METRICS_PATH = "report/metrics"

_BY_NAME = {s.name: s for s in TIME_SERIES}


@dataclass(frozen=True)
class Panel:
    """One plot of the dashboard and of the figure set: file stem, title, y-axis label, signal names."""

    key: str
    title: str
    y_label: str
    names: tuple[str, ...]


#: the dashboard's and the figure set's panels, in display order
PANELS = (
    Panel("speed", "Speed tracking", "ω [rad/s]", ("omega_m_ref", "omega_m", "omega_m_meas", "omega_m_true")),
    Panel("speed_error", "Speed error η_1", "η_1 [rad/s]", ("eta_1",)),
    Panel("currents", "Currents and reference", "i [A]", ("i_d", "i_q", "i_d_ref", "i_q_ref", "alpha_hat_1")),
    Panel("filter", "Filter error e_1 and bound ±w_1", "e_1 [A]", ("e_1", "w_1", "-w_1")),
    Panel("voltages", "Voltages and limit", "u [V]", ("u_d", "u_q", "u_abs", "u_max")),
    Panel("adaptive", "Adaptive parameters and ε", "θhat_1 [rad/s²], θhat_2 [A/s], ε", ("theta_hat_1", "theta_hat_2", "epsilon")),
    Panel("observer", "Disturbance estimates", "d_hat", ("d_hat_1", "d_hat_2")),
    Panel("saturation", "Saturation flags", "active [0/1]", ("sat_voltage", "sat_current")),
    Panel("torque", "Load and motor torque (plant truth)", "τ [N·m]", ("tau_load", "tau_e")),
    Panel("loop_timing", "Loop timing", "t [s]", ("wake_lateness_s", "compute_s")),
    Panel("bus_errors", "Overruns and bus errors", "count", ("overruns", "crc_errors", "frames_dropped")),
    Panel("bus_load", "Bus load", "load [1]", ("bus_load",)),
)


def signal(name: str) -> Signal:
    """The signal whose source attribute/column is `name` (KeyError names the known ones)."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown telemetry signal {name!r}; known: {', '.join(_BY_NAME)}") from None


def entity_path(prefix: str, path: str) -> str:
    """Absolute entity path of `path` under the recorder prefix ('' = root)."""
    prefix = prefix.strip("/")
    return f"/{prefix}/{path}" if prefix else f"/{path}"


def markdown_table() -> str:
    """The entity-path table of docs/telemetry.md (path, unit, meaning, source)."""
    lines = ["| entity path | unit | meaning | source |", "|---|---|---|---|"]
    sources = (
        (CONTROLLER, "controller `signals`"),
        (OBSERVER, "controller `signals`, if present"),
        (DERIVED, "derived"),
        (LOOP, "`loop` tuple"),
        (BUS, "`bus` tuple"),
        (PLANT, "`record_plant` row"),
    )
    for group, source in sources:
        for s in group:
            meaning = s.meaning.replace("|", "\\|")
            lines.append(f"| `{s.path}` | {s.unit} | {meaning} | {source}: `{s.name}` |")
    lines.append(f"| `{EVENTS_PATH}` | text | controller state changes and faults (TextLog, level INFO/WARN/ERROR) | `event()` |")
    lines.append(f"| `{PARAMS_PATH}/<kind>/<field>` | SI | static machine data per `PmsmPars` field; kind `nominal` or `true` | `log_parameters()` |")
    lines.append(f"| `{PARAMS_TABLE_PATH}` | text | static markdown table: nominal vs true machine data | `log_parameters()` |")
    lines.append(f"| `{REPORT_SUMMARY_PATH}` | text | static markdown: the run's verdict, the bounds it was judged by, its metrics | `log_report()` |")
    lines.append(f"| `{REPORT_METRICS_PATH}/<name>` | as report.json | static scalar per number of the report (NaN: undefined) | `log_report()` |")
    return "\n".join(lines) + "\n"
