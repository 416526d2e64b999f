"""Speed set-point prefilter: a critically damped second-order filter, discretised exactly.

    ω_ref'' = ω_f² (ω_sp − ω_ref) − 2 ω_f ω_ref'

With the set-point held over a sample (ZOH) and the error x = ω_ref − ω_sp, the
exact step over T is, with c = ω_ref' + ω_f x:

    x_{k+1}      = (x_k + c T) e^{−ω_f T}
    ω_ref'_{k+1} = (ω_ref'_k − ω_f c T) e^{−ω_f T}

so the backstepping law always gets a smooth ω_ref and its exact derivative,
never a raw step.  A step of height Δ peaks at ω_ref'_max = Δ ω_f / e, at t = 1/ω_f;
it settles to 1 % in 6.6/ω_f.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.gains import require_positive


@dataclass(frozen=True)
class PrefilterPars:
    """bandwidth ω_f [rad/s] of the critically damped pair of poles."""

    bandwidth: float = 20.0

    def __post_init__(self) -> None:
        require_positive(self, "bandwidth")


class SpeedPrefilter:
    """`step(setpoint, dt)` → (ω_ref, ω_ref') after advancing one sample."""

    __slots__ = ("bandwidth", "omega_m_ref", "omega_m_ref_dot", "_dt", "_decay")

    def __init__(self, pars: PrefilterPars) -> None:
        self.bandwidth = pars.bandwidth
        self._dt = -1.0
        self._decay = 0.0
        self.reset()

    def reset(self, omega_m_ref: float = 0.0) -> None:
        """Rest at ω_ref with zero acceleration."""
        self.omega_m_ref = omega_m_ref
        self.omega_m_ref_dot = 0.0

    def step(self, setpoint: float, dt: float) -> tuple[float, float]:
        if dt != self._dt:
            self._dt = dt
            self._decay = math.exp(-self.bandwidth * dt)
        w = self.bandwidth
        x = self.omega_m_ref - setpoint
        c_t = (self.omega_m_ref_dot + w * x) * dt
        self.omega_m_ref = setpoint + (x + c_t) * self._decay
        self.omega_m_ref_dot = (self.omega_m_ref_dot - w * c_t) * self._decay
        return self.omega_m_ref, self.omega_m_ref_dot
