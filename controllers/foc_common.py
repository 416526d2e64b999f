"""What both FOC controllers share: the nominal machine constants and the output stage.

Output stage, per step: limit the dq voltage to |u_dq| ≤ u_max = u_dc/√3 (scaling
the vector), then inverse Park at θ_e + a·ω_e·T.  With D samples of
computational delay the voltage computed from the sample at t_k is applied over
[t_{k+D}, t_{k+D+1}], where the rotor angle averages θ_e(t_k) + (D + ½) ω_e T;
a = D + ½ (delay compensation on) rotates the voltage there, a = 0 applies it
at θ_e(t_k).
"""

from __future__ import annotations

import math

from controllers.compiled import kernel
from dataclasses import dataclass

from controllers.faults import ControllerFault
from controllers.transforms import inverse_park, limit_voltage_d_first

@dataclass(frozen=True)
class FocMachine:
    """The controller's nominal machine (from a `PmsmPars`) and the constants the laws use.

    g_1(i_d) = kt_J + kr_J i_d = 1.5 n_p ((L_d − L_q) i_d + ψ_f) / J  [rad/s² per A].
    """

    n_p: float
    R_s: float
    L_d: float
    L_q: float
    psi_f: float
    J: float
    B: float
    u_max: float
    i_max: float

    @classmethod
    def from_pmsm(cls, pars) -> FocMachine:
        return cls(n_p=float(pars.n_p), R_s=pars.R_s, L_d=pars.L_d, L_q=pars.L_q, psi_f=pars.psi_f,
                   J=pars.J, B=pars.B, u_max=pars.u_dc / math.sqrt(3.0), i_max=pars.i_max)

    @property
    def kt_J(self) -> float:
        return 1.5 * self.n_p * self.psi_f / self.J

    @property
    def omega_m_voltage_limit(self) -> float:
        """u_max / (n_p ψ_f): the mechanical speed at which the back-EMF alone takes the whole voltage [rad/s]."""
        return self.u_max / (self.n_p * self.psi_f)

    @property
    def kr_J(self) -> float:
        return 1.5 * self.n_p * (self.L_d - self.L_q) / self.J


@kernel
def output_stage(u_d: float, u_q: float, theta_e: float, omega_e: float, dt: float,
                 u_max: float, advance: float) -> tuple[float, float, float, float, bool]:
    """Limit u_dq to u_max (d axis first) and rotate to αβ at θ_e + advance·ω_e·dt.

    Returns (u_α, u_β, u_d, u_q, saturated) with the limited u_d, u_q.
    """
    u_d, u_q, saturated = limit_voltage_d_first(u_d, u_q, u_max)
    u_alpha, u_beta = inverse_park(u_d, u_q, theta_e + advance * omega_e * dt)
    return u_alpha, u_beta, u_d, u_q, saturated


#: the advance margin fades out between these fractions of the voltage-limit speed u_max / (n_p ψ_f)
MARGIN_FADE_START = 0.8
MARGIN_FADE_END = 1.0


@kernel
def advance_samples(nominal: float, margin: float, omega_m: float, omega_m_voltage_limit: float) -> float:
    """The angle advance a [samples] of `output_stage`: nominal + margin · fade(|ω_m|).

    nominal = delay_samples + ½ is exact for the modelled delay; the margin hedges one unknown extra
    sample.  fade = 1 below MARGIN_FADE_START · ω_lim, 0 above MARGIN_FADE_END · ω_lim, linear
    between, ω_lim = u_max / (n_p ψ_f) (no-load speed at the voltage limit): at the voltage limit the
    current loop cannot correct a rotation of the applied voltage any more, and an over-advance there
    acts as uncontrolled field weakening (measured: half a sample of it trips the drive at 193 rad/s).
    """
    if margin == 0.0:
        return nominal
    x = (abs(omega_m) / omega_m_voltage_limit - MARGIN_FADE_START) / (MARGIN_FADE_END - MARGIN_FADE_START)
    return nominal + margin * min(1.0, max(0.0, 1.0 - x))


def check_finite(values: dict[str, float]) -> None:
    """Raise ControllerFault naming the first non-finite entry (called once a cheap check failed).

    If every entry is finite the cheap check overflowed on their sum: that is a fault too.
    """
    for name, value in values.items():
        if not math.isfinite(value):
            raise ControllerFault(name, value)
    raise ControllerFault("state magnitude", math.inf)
