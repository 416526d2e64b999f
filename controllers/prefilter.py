"""Speed set-point prefilter: a critically damped second-order filter, discretised exactly.

    ω_ref'' = ω_f² (ω_sp − ω_ref) − 2 ω_f ω_ref'

With the set-point held over a sample (ZOH) and the error x = ω_ref − ω_sp, the
exact step over T is, with c = ω_ref' + ω_f x:

    x_{k+1}      = (x_k + c T) e^{−ω_f T}
    ω_ref'_{k+1} = (ω_ref'_k − ω_f c T) e^{−ω_f T}

so the backstepping law always gets a smooth ω_ref and its exact derivative,
never a raw step.  A step of height Δ peaks at ω_ref'_max = Δ ω_f / e, at t = 1/ω_f;
it settles to 1 % in 6.6/ω_f.  The step is the kernel `prefilter_step` (the Python face's and the
compiled offline loop's, hil.engine.sil_loop).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.compiled import kernel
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
        self.bandwidth = float(pars.bandwidth)
        self._dt = -1.0
        self._decay = 0.0
        self.reset()

    def reset(self, omega_m_ref: float = 0.0) -> None:
        """Rest at ω_ref with zero acceleration."""
        self.omega_m_ref = float(omega_m_ref)
        self.omega_m_ref_dot = 0.0

    def decay(self, dt: float) -> float:
        """e^{−ω_f dt}, computed once per sample period."""
        if dt != self._dt:
            self._dt = dt
            self._decay = math.exp(-self.bandwidth * dt)
        return self._decay

    def step(self, setpoint: float, dt: float) -> tuple[float, float]:
        decay = self._decay if dt == self._dt else self.decay(dt)
        self.omega_m_ref, self.omega_m_ref_dot = prefilter_step(self.omega_m_ref, self.omega_m_ref_dot, setpoint,
                                                                self.bandwidth, decay, dt)
        return self.omega_m_ref, self.omega_m_ref_dot


@kernel
def prefilter_step(omega_m_ref: float, omega_m_ref_dot: float, setpoint: float, w: float, decay: float,
                   dt: float) -> tuple[float, float]:
    """(ω_ref, ω_ref') one sample of dt later (module docstring), decay = e^{−w dt}."""
    x = omega_m_ref - setpoint
    c_t = (omega_m_ref_dot + w * x) * dt
    return setpoint + (x + c_t) * decay, (omega_m_ref_dot - w * c_t) * decay
