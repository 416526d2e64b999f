"""Averaged (dead-time-free) two-level inverter: the αβ voltage the machine actually receives.

Over one PWM period an ideal inverter with space-vector modulation delivers the commanded αβ
vector exactly while it lies inside the modulation limit, so the averaged model is a limiter:

- ``"circle"`` (default): the linear range |u_αβ| ≤ u_dc/√3 (the inscribed circle of the
  hexagon); a longer vector is scaled onto the circle, keeping its angle.
- ``"hexagon"``: the full hexagon (overmodulation, six-step at the corners); a vector outside is
  scaled radially onto the hexagon edge, |u| ≤ 2 u_dc/3 at the corners.

A non-finite command is applied as 0 V (and counted): it must never reach the integrator.
"""

from __future__ import annotations

import math

_SQRT3 = math.sqrt(3.0)
_SECTOR = math.pi / 3.0
LIMITS = ("circle", "hexagon")


class Inverter:
    """``apply(u_alpha_ref, u_beta_ref) -> (u_alpha, u_beta)`` with ``saturated`` (last call) and counters."""

    def __init__(self, u_dc: float, limit: str = "circle") -> None:
        if not (math.isfinite(u_dc) and u_dc > 0.0):
            raise ValueError(f"u_dc must be a finite voltage > 0 V, got {u_dc!r}")
        if limit not in LIMITS:
            raise ValueError(f"limit must be one of {', '.join(LIMITS)}, got {limit!r}")
        self.u_dc = u_dc
        self.limit = limit
        self.u_max = u_dc / _SQRT3
        self.saturated = False
        self.saturated_count = 0
        self.nonfinite_count = 0

    def max_amplitude(self, angle: float) -> float:
        """Largest |u| the inverter can apply at αβ angle ``angle`` [rad]."""
        if self.limit == "circle":
            return self.u_max
        phi = math.fmod(angle, _SECTOR)
        if phi < 0.0:
            phi += _SECTOR
        # hexagon edge at distance u_dc/√3 from the centre, vertices at 2 u_dc/3 every 60°
        return self.u_max / math.cos(phi - 0.5 * _SECTOR)

    def apply(self, u_alpha: float, u_beta: float) -> tuple[float, float]:
        """The applied αβ voltage [V]; sets ``saturated`` when the command was scaled down."""
        magnitude = math.hypot(u_alpha, u_beta)
        if not math.isfinite(magnitude):
            self.nonfinite_count += 1
            self.saturated = False
            return 0.0, 0.0
        limit = self.u_max if self.limit == "circle" else self.max_amplitude(math.atan2(u_beta, u_alpha))
        if magnitude <= limit:
            self.saturated = False
            return u_alpha, u_beta
        self.saturated = True
        self.saturated_count += 1
        scale = limit / magnitude
        return u_alpha * scale, u_beta * scale
