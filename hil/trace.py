"""Per-tick traces of a run: preallocated numpy columns, filled by index (no allocation per tick).

Both the offline engine and the controller node record the controller's `signals` here; the
metrics of a run are computed from these columns, so offline and bus runs are judged alike.
"""

from __future__ import annotations

import numpy as np

from hil.metrics import Traces, compute_metrics

#: controller signals traced per tick (attribute names of `controller.signals`)
CONTROLLER_SIGNALS = (
    "omega_m_ref", "omega_m", "eta_1", "eta_2", "i_d", "i_q", "i_d_ref", "i_q_ref", "alpha_hat_1",
    "e_1", "w_1", "theta_hat_1", "theta_hat_2", "epsilon", "u_d", "u_q", "u_abs", "u_max",
    "sat_voltage", "sat_current",
)


class TraceBuffer:
    """Columns `t` plus CONTROLLER_SIGNALS plus `extra` names, `capacity` rows."""

    def __init__(self, capacity: int, extra: tuple[str, ...] = ()) -> None:
        self.capacity = capacity
        self.names = ("t",) + CONTROLLER_SIGNALS + extra
        self.columns = {name: np.full(capacity, np.nan) for name in self.names}
        self._ctrl = [(self.columns[name], name) for name in CONTROLLER_SIGNALS]
        self._t = self.columns["t"]
        self.rows = 0

    def record(self, k: int, t_s: float, signals) -> bool:
        """Store row k from the controller's signals; False (and nothing stored) past capacity."""
        if k >= self.capacity:
            return False
        self._t[k] = t_s
        for col, name in self._ctrl:
            col[k] = getattr(signals, name)
        if k >= self.rows:
            self.rows = k + 1
        return True

    def view(self) -> dict[str, np.ndarray]:
        """The filled rows of every column."""
        return {name: col[: self.rows] for name, col in self.columns.items()}


def traces_of(columns: dict[str, np.ndarray]) -> Traces:
    """The metric inputs over the recorded rows (ticks skipped in real time hold NaN and are left out)."""
    rows = np.isfinite(columns["t"]) & np.isfinite(columns["omega_m"])
    e1 = np.abs(columns["e_1"][rows]) / columns["w_1"][rows]
    return Traces(
        t_s=columns["t"][rows],
        omega_m_ref=columns["omega_m_ref"][rows],
        omega_m=columns["omega_m"][rows],
        e1_over_w1=e1,
        u_abs=columns["u_abs"][rows],
        saturated=np.maximum(columns["sat_voltage"][rows], columns["sat_current"][rows]),
    )


def scenario_metrics(scenario, columns: dict[str, np.ndarray]) -> dict:
    """compute_metrics windowed by the scenario's set-point and load events."""
    load_times = tuple(scenario.plant.load.event_times()) if hasattr(scenario.plant.load, "event_times") else ()
    return compute_metrics(traces_of(columns), scenario.setpoint.events(), load_times)
