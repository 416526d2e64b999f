"""Per-tick traces of a run: one tuple of the controller's signals per tick, numpy columns on demand.

Both the offline engine and the controller node record the controller's `signals.snapshot()`
here (the same tuple goes to the telemetry recorder); the metrics of a run are computed from
these columns, so offline and bus runs are judged alike.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.signals import ALL_SIGNAL_NAMES
from hil.results.metrics import Traces, compute_metrics

#: controller signals traced per tick: the order of `controller.signals.snapshot()`
CONTROLLER_SIGNALS = ALL_SIGNAL_NAMES


class TraceBuffer:
    """Columns `t` plus CONTROLLER_SIGNALS plus `extra` names, `capacity` rows.

    Per tick `record` stores the tuple of the controller's signals (`signals.snapshot()`, in
    CONTROLLER_SIGNALS order) in a preallocated list; `view` turns the rows into numpy columns.  The `extra`
    columns are numpy arrays in `columns`, written by index by their owner.  A row never recorded
    (a tick skipped in real time) reads as NaN.
    """

    def __init__(self, capacity: int, extra: tuple[str, ...] = ()) -> None:
        self.capacity = capacity
        self.names = ("t",) + CONTROLLER_SIGNALS + extra
        self.columns = {name: np.full(capacity, np.nan) for name in extra}
        self._t = [math.nan] * capacity
        self._rows: list[tuple | None] = [None] * capacity
        self.rows = 0

    def record(self, k: int, t_s: float, values: tuple) -> bool:
        """Store row k: `values` in CONTROLLER_SIGNALS order; False (and nothing stored) past capacity."""
        if k >= self.capacity:
            return False
        self._t[k] = t_s
        self._rows[k] = values
        if k >= self.rows:
            self.rows = k + 1
        return True

    def view(self) -> dict[str, np.ndarray]:
        """The filled rows of every column."""
        n = self.rows
        missing = (math.nan,) * len(CONTROLLER_SIGNALS)
        table = np.array([row if row is not None else missing for row in self._rows[:n]], dtype=float)
        table = table.reshape(n, len(CONTROLLER_SIGNALS))
        out = {"t": np.array(self._t[:n], dtype=float)}
        out.update({name: table[:, i] for i, name in enumerate(CONTROLLER_SIGNALS)})
        out.update({name: col[:n] for name, col in self.columns.items()})
        return out


def traces_row_mask(columns: dict[str, np.ndarray]) -> np.ndarray:
    """The rows traces_of keeps: finite t, measured and estimated speed."""
    return np.isfinite(columns["t"]) & np.isfinite(columns["omega_m_meas"]) & np.isfinite(columns["omega_m"])


def traces_of(columns: dict[str, np.ndarray]) -> Traces:
    """The metric inputs over the recorded rows (ticks skipped in real time hold NaN and are left out)."""
    rows = traces_row_mask(columns)
    e1 = np.abs(columns["e_1"][rows]) / columns["w_1"][rows]
    return Traces(
        t_s=columns["t"][rows],
        omega_m_ref=columns["omega_m_ref"][rows],
        omega_m=columns["omega_m_meas"][rows],
        omega_m_est=columns["omega_m"][rows],
        e1_over_w1=e1,
        u_abs=columns["u_abs"][rows],
        saturated=np.maximum(columns["sat_voltage"][rows], columns["sat_current"][rows]),
    )


def scenario_metrics(scenario, columns: dict[str, np.ndarray]) -> dict:
    """compute_metrics windowed by the scenario's set-point and load events."""
    load_times = tuple(scenario.plant.load.event_times()) if hasattr(scenario.plant.load, "event_times") else ()
    return compute_metrics(traces_of(columns), scenario.setpoint.events(), load_times)
