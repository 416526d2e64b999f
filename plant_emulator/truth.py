"""The plant's truth for telemetry: a step hook recording the true state and load of every plant period."""

from __future__ import annotations


def truth_hook(recorder):
    """hook(node, t_s, tau_load) for PlantNode: one row (ω_m, i_d, i_q, τ_load, τ_e) in hil.signals.PLANT order."""

    def hook(node, t_s: float, tau_load: float) -> None:
        m = node.model
        recorder.record_plant(t_s, (m.omega_m, m.i_d, m.i_q, tau_load, m.tau_e))

    return hook
