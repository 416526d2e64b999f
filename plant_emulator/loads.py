"""Load-torque profiles: ``torque(t, omega_m) -> τ_load`` [N·m], positive opposing positive speed.

Active loads (a dynamometer in torque control, a hoist): the torque does not depend on the sign of the
speed, so a machine whose inverter is off is braked through zero and driven backwards by a non-zero
load (docs/plant.md, "Safe state"); only SpeedProportionalLoad with no offset lets it coast to rest.

Each profile is a frozen dataclass; ``event_times()`` lists the instants where the load changes
abruptly (metrics window their settling-time measurements on them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ConstantLoad:
    """τ_load = tau_load."""

    tau_load: float = 0.0

    def torque(self, t: float, omega_m: float) -> float:
        return self.tau_load

    def event_times(self) -> tuple[float, ...]:
        return ()


@dataclass(frozen=True)
class StepLoad:
    """τ_load = tau_before for t < t_step, tau_after from t_step on (a step of zero size is no load event)."""

    t_step: float
    tau_after: float
    tau_before: float = 0.0

    def torque(self, t: float, omega_m: float) -> float:
        return self.tau_after if t >= self.t_step else self.tau_before

    def event_times(self) -> tuple[float, ...]:
        return (self.t_step,) if self.tau_after != self.tau_before else ()


@dataclass(frozen=True)
class RampLoad:
    """τ_load = tau_start + slope · (t − t_start) from t_start on (slope in N·m/s), clipped to |τ_load| ≤ tau_limit."""

    slope: float
    t_start: float = 0.0
    tau_start: float = 0.0
    tau_limit: float = float("inf")

    def torque(self, t: float, omega_m: float) -> float:
        tau = self.tau_start + self.slope * (t - self.t_start) if t >= self.t_start else self.tau_start
        return max(-self.tau_limit, min(self.tau_limit, tau))

    def event_times(self) -> tuple[float, ...]:
        return ()


@dataclass(frozen=True)
class SpeedProportionalLoad:
    """τ_load = tau_offset + coefficient · ω_m (coefficient in N·m·s/rad; a viscous load)."""

    coefficient: float
    tau_offset: float = 0.0

    def torque(self, t: float, omega_m: float) -> float:
        return self.tau_offset + self.coefficient * omega_m

    def event_times(self) -> tuple[float, ...]:
        return ()


@dataclass(frozen=True)
class PeriodicLoad:
    """τ_load = tau_offset + amplitude · sin(2π frequency_hz (t − t_start)) from t_start on, tau_offset before
    (a reciprocating compressor, a cam, an unbalanced crank)."""

    amplitude: float
    frequency_hz: float
    tau_offset: float = 0.0
    t_start: float = 0.0

    def torque(self, t: float, omega_m: float) -> float:
        if t < self.t_start:
            return self.tau_offset
        return self.tau_offset + self.amplitude * math.sin(2.0 * math.pi * self.frequency_hz * (t - self.t_start))

    def event_times(self) -> tuple[float, ...]:
        return ()


LoadProfile = ConstantLoad | StepLoad | RampLoad | SpeedProportionalLoad | PeriodicLoad
