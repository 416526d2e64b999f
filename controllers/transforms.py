"""Clarke and Park transforms (amplitude-invariant) and voltage-vector limiting.

Amplitude-invariant Clarke: a balanced set of phase amplitude X maps to an αβ
vector of length X (not √(3/2)·X), so |i_αβ| is the phase-current peak.
"""

from __future__ import annotations

import math

from controllers.compiled import WITHIN_SHORTCUT, hypot, kernel, surely_within

_SQRT3 = math.sqrt(3.0)
_INV_SQRT3 = 1.0 / _SQRT3


@kernel
def clarke(i_a: float, i_b: float) -> tuple[float, float]:
    """Phase currents → αβ, with i_c = −i_a − i_b.

    i_α = i_a,  i_β = (i_a + 2 i_b) / √3.
    """
    return i_a, (i_a + 2.0 * i_b) * _INV_SQRT3


@kernel
def inverse_clarke(x_alpha: float, x_beta: float) -> tuple[float, float, float]:
    """αβ → phase quantities (a, b, c), zero-sequence free.

    a = x_α,  b = −x_α/2 + (√3/2) x_β,  c = −x_α/2 − (√3/2) x_β.
    """
    half_alpha = -0.5 * x_alpha
    beta_part = 0.5 * _SQRT3 * x_beta
    return x_alpha, half_alpha + beta_part, half_alpha - beta_part


@kernel
def park(x_alpha: float, x_beta: float, theta_e: float) -> tuple[float, float]:
    """αβ → dq at electrical angle θ_e.

    x_d = cos θ_e x_α + sin θ_e x_β,  x_q = −sin θ_e x_α + cos θ_e x_β.
    """
    c = math.cos(theta_e)
    s = math.sin(theta_e)
    return c * x_alpha + s * x_beta, c * x_beta - s * x_alpha


@kernel
def inverse_park(x_d: float, x_q: float, theta_e: float) -> tuple[float, float]:
    """dq → αβ at electrical angle θ_e.

    x_α = cos θ_e x_d − sin θ_e x_q,  x_β = sin θ_e x_d + cos θ_e x_q.
    """
    c = math.cos(theta_e)
    s = math.sin(theta_e)
    return c * x_d - s * x_q, s * x_d + c * x_q


@kernel
def limit_voltage_d_first(u_d: float, u_q: float, u_max: float) -> tuple[float, float, bool]:
    """Limit (u_d, u_q) to the disc |u| ≤ u_max with the d axis first.

        u_d' = clamp(u_d, ±u_max),   u_q' = sign(u_q) · min(|u_q|, √(u_max² − u_d'²))

    The d-axis current loop keeps the voltage it needs to hold i_d at its reference and the
    q axis gets what is left: scaling the vector instead lets i_d run positive at the voltage
    limit, which raises the back-EMF and costs speed (docs/controller.md §4).  For the linear
    modulation range of a two-level inverter, u_max = u_dc/√3.  Returns (u_d', u_q', saturated).
    """
    if (WITHIN_SHORTCUT and surely_within(u_d, u_q, u_max)) or hypot(u_d, u_q) <= u_max:
        return u_d, u_q, False
    u_d = max(-u_max, min(u_max, u_d))
    return u_d, math.copysign(min(abs(u_q), math.sqrt(max(0.0, u_max * u_max - u_d * u_d))), u_q), True
