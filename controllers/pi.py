"""PI controller with back-calculation anti-windup.

    u = k_p e + I,        I_{k+1} = I_k + T (k_i e_k + (k_i / k_p)(u_applied − u))

u is the unsaturated output; u_applied is what was actually applied after the
caller's limit.  While u_applied = u this is the plain PI; while the output is
limited, the back-calculation term (tracking gain k_i/k_p, the "realisable
reference" form) makes the integrator follow the limited output instead of
winding up.
"""

from __future__ import annotations

import math

from controllers.compiled import kernel
from dataclasses import dataclass


@dataclass(frozen=True)
class PiPars:
    """Proportional gain k_p and integral gain k_i (units: output per error, output per error·s)."""

    kp: float
    ki: float

    def __post_init__(self) -> None:
        if not (self.kp > 0.0 and math.isfinite(self.kp)):
            raise ValueError(f"PI kp must be positive and finite, got {self.kp!r}")
        if not (self.ki >= 0.0 and math.isfinite(self.ki)):
            raise ValueError(f"PI ki must be non-negative and finite, got {self.ki!r}")


class PiController:
    """`output(e)` gives u; `update(e, u, u_applied, dt)` advances the integrator."""

    __slots__ = ("kp", "ki", "k_track", "integral")

    def __init__(self, pars: PiPars) -> None:
        self.kp = pars.kp
        self.ki = pars.ki
        self.k_track = pars.ki / pars.kp
        self.integral = 0.0

    def reset(self, integral: float = 0.0) -> None:
        self.integral = integral

    def output(self, error: float) -> float:
        """u = k_p e + I (`pi_output`)."""
        return pi_output(self.kp, self.integral, error)

    def update(self, error: float, u: float, u_applied: float, dt: float) -> None:
        """I += T (k_i e + (k_i/k_p)(u_applied − u)) (`pi_integral`)."""
        self.integral = pi_integral(self.integral, self.ki, self.k_track, error, u, u_applied, dt)


@kernel
def pi_output(kp: float, integral: float, error: float) -> float:
    """u = k_p e + I."""
    return kp * error + integral


@kernel
def pi_integral(integral: float, ki: float, k_track: float, error: float, u: float, u_applied: float,
                dt: float) -> float:
    """I_{k+1} = I_k + T (k_i e_k + k_track (u_applied − u)), k_track = k_i / k_p."""
    return integral + dt * (ki * error + k_track * (u_applied - u))
