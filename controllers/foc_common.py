"""What both FOC controllers share (building blocks any controller may use, through controllers/api.py):
the nominal machine constants, the current limit, the delay compensation and the output stage.

Current limit, per step: i_q* = clamp(i_q,unlimited, ±i_max), reported as saturated (`limit_current`); the
caller's integrators back-calculate or freeze from it (controllers/pi.py).

Delay compensation, in seconds: with D samples of computational delay at period T the voltage computed
from the sample at t_k is applied over [t_{k+D}, t_{k+D+1}], where the rotor angle averages
θ_e(t_k) + ω_e (D + ½) T.  The advance t_adv = (D + ½) T + t_margin · fade(|ω_m|) (`advance_time`): the
loop's real delay, whatever T, plus a margin [s] for an unknown extra delay (a time too: a transport
delay does not scale with the sample period).  Counted in samples the margin grew with T (0.75 sample at
T = 2 ms is 39° electrical at 150 rad/s) and made the law limit-cycle.

Output stage, per step: limit the dq voltage to |u_dq| ≤ u_max = u_dc/√3 (d axis first), then inverse
Park at θ_e + ω_e t_adv (t_adv = 0: at θ_e(t_k)).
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
def limit_current(i_unlimited: float, i_max: float) -> tuple[float, bool]:
    """(clamp(i_unlimited, ±i_max), |i_unlimited| > i_max): the current reference and whether it is limited."""
    saturated = abs(i_unlimited) > i_max
    return (math.copysign(i_max, i_unlimited) if saturated else i_unlimited), saturated


@kernel
def voltage_constants(u_dc: float, n_p: float, psi_f: float, field_weakening_ratio: float) -> tuple[float, float, float]:
    """A law's voltage-dependent constants for the DC-link voltage u_dc [V]: (u_max = u_dc/√3, the field-weakening
    voltage ratio · u_max, the voltage-limit speed u_max/(n_p ψ_f)) — the expressions of FocMachine and the laws'
    constructors, so the nominal u_dc gives their floats."""
    u_max = u_dc / math.sqrt(3.0)
    return u_max, field_weakening_ratio * u_max, u_max / (n_p * psi_f)


@kernel
def output_stage(u_d: float, u_q: float, theta_e: float, omega_e: float, u_max: float,
                 advance_s: float) -> tuple[float, float, float, float, bool]:
    """Limit u_dq to u_max (d axis first) and rotate to αβ at θ_e + ω_e t_adv, t_adv = `advance_s` [s].

    Returns (u_α, u_β, u_d, u_q, saturated) with the limited u_d, u_q.
    """
    u_d, u_q, saturated = limit_voltage_d_first(u_d, u_q, u_max)
    u_alpha, u_beta = inverse_park(u_d, u_q, theta_e + omega_e * advance_s)
    return u_alpha, u_beta, u_d, u_q, saturated


#: the advance margin fades out between these fractions of the voltage-limit speed u_max / (n_p ψ_f)
MARGIN_FADE_START = 0.8
MARGIN_FADE_END = 1.0


@kernel
def advance_time(delay_advance: float, margin_s: float, dt: float, omega_m: float,
                 omega_m_voltage_limit: float) -> float:
    """The angle advance t_adv [s] of `output_stage`: delay_advance · dt + margin_s · fade(|ω_m|).

    delay_advance = D + ½ (0: no delay compensation) makes the first term the loop's real delay for D
    samples of computational delay at the period dt [s]; the margin [s] hedges an unknown extra delay.
    fade = 1 below MARGIN_FADE_START · ω_lim, 0 above MARGIN_FADE_END · ω_lim, linear between,
    ω_lim = u_max / (n_p ψ_f) (no-load speed at the voltage limit): at the voltage limit the current loop
    cannot correct a rotation of the applied voltage any more, and an over-advance there acts as
    uncontrolled field weakening (measured: half a sample of it at 1 ms trips the drive at 193 rad/s).
    """
    nominal = delay_advance * dt
    if margin_s == 0.0:
        return nominal
    x = (abs(omega_m) / omega_m_voltage_limit - MARGIN_FADE_START) / (MARGIN_FADE_END - MARGIN_FADE_START)
    return nominal + margin_s * min(1.0, max(0.0, 1.0 - x))


def check_finite(values: dict[str, float]) -> None:
    """Raise ControllerFault naming the first non-finite entry (called once a cheap check failed).

    If every entry is finite the cheap check overflowed on their sum: that is a fault too.
    """
    for name, value in values.items():
        if not math.isfinite(value):
            raise ControllerFault(name, value)
    raise ControllerFault("state magnitude", math.inf)
