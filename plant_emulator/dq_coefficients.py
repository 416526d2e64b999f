"""The dq model's coefficients from the machine data, one definition for the modulating model
(plant_emulator.model.PmsmModel) and the gates-off diode bridge (plant_emulator.off_state.DiodeBridge),
which each keep them as attributes of the same names for their hot paths."""

from __future__ import annotations

from plant_emulator.params import PmsmPars


def dq_coefficients(pars: PmsmPars) -> dict[str, float]:
    """Attribute name → value, the terms of
    L_d i_d' = u_d − R_s i_d + n_p ω_m L_q i_q,   L_q i_q' = u_q − R_s i_q − n_p ω_m (L_d i_d + ψ_f),
    J ω_m' = 1.5 n_p (ψ_f i_q + (L_d − L_q) i_d i_q) − B ω_m − τ_load, divided out once."""
    n_p = float(pars.n_p)
    return {
        "_n_p": n_p,
        "_inv_L_d": 1.0 / pars.L_d,
        "_inv_L_q": 1.0 / pars.L_q,
        "_R_L_d": pars.R_s / pars.L_d,
        "_R_L_q": pars.R_s / pars.L_q,
        "_pLq_Ld": n_p * pars.L_q / pars.L_d,
        "_pLd_Lq": n_p * pars.L_d / pars.L_q,
        "_ppsi_Lq": n_p * pars.psi_f / pars.L_q,
        "_inv_J": 1.0 / pars.J,
        "_kt_J": 1.5 * n_p * pars.psi_f / pars.J,
        "_kr_J": 1.5 * n_p * (pars.L_d - pars.L_q) / pars.J,
        "_B_J": pars.B / pars.J,
    }
