"""Observers of the plant: the truth hook for telemetry and PlantTrace (per-period state for tests and --trace)."""

from __future__ import annotations

from array import array

import numpy as np


def truth_hook(recorder):
    """A plant_emulator.plant.PlantHook sending `recorder` one `truth()` row (TRUTH_SIGNALS order) per step."""

    def hook(subject, t_s: float, tau_load: float) -> None:
        recorder.record_plant(t_s, subject.truth())

    return hook


#: columns of PlantTrace, one row per plant period: the state at t and what is held over [t, t + dt]
TRACE_COLUMNS = ("t", "u_alpha", "u_beta", "tau_load", "i_d", "i_q", "omega_m", "theta_e", "tau_e", "state", "faults")


class PlantTrace:
    """PlantHook of a PlantNode recording the applied voltage, the true state and the node's state per
    plant period (for tests and --trace).

    Rows go into growing `array('d')` columns (no per-row objects besides the floats).
    """

    def __init__(self) -> None:
        self.columns = {name: array("d") for name in TRACE_COLUMNS}
        self._append = tuple(self.columns[name].append for name in TRACE_COLUMNS)

    def __call__(self, node, t_s: float, tau_load: float) -> None:
        m = node.model
        a = self._append
        a[0](t_s)
        a[1](node.u_alpha)
        a[2](node.u_beta)
        a[3](tau_load)
        a[4](m.i_d)
        a[5](m.i_q)
        a[6](m.omega_m)
        a[7](m.theta_e)
        a[8](m.tau_e)
        a[9](node.state)
        a[10](node.faults)

    def __len__(self) -> int:
        return len(self.columns["t"])

    def arrays(self) -> dict:
        """The columns as numpy arrays."""
        return {name: np.frombuffer(col, dtype=float).copy() for name, col in self.columns.items()}

    def save(self, path: str) -> None:
        """Write .npz (numpy) or .csv (header row, full float precision) by the file suffix."""
        arrays = self.arrays()
        if path.endswith(".npz"):
            np.savez(path, **arrays)
        else:
            np.savetxt(path, np.column_stack([arrays[n] for n in TRACE_COLUMNS]), delimiter=",",
                       header=",".join(TRACE_COLUMNS), comments="", fmt="%.17g")
