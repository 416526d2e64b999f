"""Disturbance observer for one strict-feedback layer: an engineering addition, not in the paper.

Layer i of the plant, with the lumped unknown Δf_i (load torque / J, parameter
error) taken as constant between updates:

    x_i' = g_i v + f_i + Δf_i,     Δf_i' = 0,

where v is what drives the layer (i_q for the speed layer, the applied u_q for
the current layer) and drive = g_i v + f_i is the known rate.  Sampled observer
(forward Euler with output injection), measured x_i:

    xhat_{k+1} = xhat_k + T (drive_k + dhat_k + l_1 (x_i − xhat_k))
    dhat_{k+1} = dhat_k + T l_2 (x_i − xhat_k)

with l_1, l_2 placing both observer poles at z = e^{−p T} (bandwidth p [rad/s]):
l_1 = 2 (1 − e^{−pT}) / T,  l_2 = (e^{−2pT} − 1 + T l_1) / T².
dhat enters the known part f_i of the backstepping law, so the adaptive robust
term only has to cover the residual (docs/controller.md).
"""

from __future__ import annotations

import math

from controllers.compiled import kernel


class DisturbanceObserver:
    """`update(x, drive, dt)` with drive = g_i v + f_i; `d_hat` estimates Δf_i (units of x per s)."""

    __slots__ = ("bandwidth", "x_hat", "d_hat", "_dt", "_l1", "_l2", "_started")

    def __init__(self, bandwidth: float) -> None:
        if not (bandwidth > 0.0 and math.isfinite(bandwidth)):
            raise ValueError(f"observer bandwidth must be positive and finite, got {bandwidth!r}")
        self.bandwidth = bandwidth
        self._dt = -1.0
        self._l1 = 0.0
        self._l2 = 0.0
        self.reset()

    def reset(self) -> None:
        self.x_hat = 0.0
        self.d_hat = 0.0
        self._started = False

    def _gains(self, dt: float) -> None:
        z = math.exp(-self.bandwidth * dt)
        self._dt = dt
        self._l1 = 2.0 * (1.0 - z) / dt
        self._l2 = (z * z - 1.0 + dt * self._l1) / (dt * dt)

    def gains_for(self, dt: float) -> tuple[float, float]:
        """(l_1, l_2) for the sample period dt [s] (computed when dt changes)."""
        if dt != self._dt:
            self._gains(dt)
        return self._l1, self._l2

    def update(self, x: float, drive: float, dt: float) -> None:
        if dt != self._dt:
            self._gains(dt)
        self.x_hat, self.d_hat = observer_update(x, drive, dt, self._l1, self._l2, self._started, self.x_hat,
                                                 self.d_hat)
        self._started = True


@kernel
def observer_update(x: float, drive: float, dt: float, l1: float, l2: float, started: bool, x_hat: float,
                    d_hat: float) -> tuple[float, float]:
    """(xhat_{k+1}, dhat_{k+1}) of the module docstring; not `started`: xhat starts at the measured x."""
    if not started:
        x_hat = x
    innovation = x - x_hat
    return x_hat + dt * (drive + d_hat + l1 * innovation), d_hat + dt * l2 * innovation
