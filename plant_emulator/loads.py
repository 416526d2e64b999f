"""Load-torque profiles: ``torque(t, omega_m) -> τ_load`` [N·m], positive opposing positive speed.

Active loads (a dynamometer in torque control, a hoist): the torque does not depend on the sign of the
speed, so a machine whose inverter is off is braked through zero and driven backwards by a non-zero
load (docs/plant.md, "Safe state"); only SpeedProportionalLoad with no offset lets it coast to rest.

Each profile is a frozen dataclass; ``event_times()`` lists the instants where the load changes
abruptly (metrics window their settling-time measurements on them). Its equation is computed by the
kernel `load_torque` (one source for the Python face and the compiled offline loop, hil.engine.sil_loop):
``kernel_args`` is the profile as that kernel's (kind, a, b, c, d).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from controllers.compiled import kernel

#: `load_torque`'s kinds
CONSTANT, STEP, RAMP, SPEED_PROPORTIONAL, PERIODIC = range(5)


@dataclass(frozen=True)
class ConstantLoad:
    """τ_load = tau_load."""

    tau_load: float = 0.0

    @functools.cached_property
    def kernel_args(self) -> tuple[int, float, float, float, float]:
        return CONSTANT, float(self.tau_load), 0.0, 0.0, 0.0

    def torque(self, t: float, omega_m: float) -> float:
        return load_torque(*self.kernel_args, t, omega_m)

    def event_times(self) -> tuple[float, ...]:
        return ()


@dataclass(frozen=True)
class StepLoad:
    """τ_load = tau_before for t < t_step, tau_after from t_step on (a step of zero size is no load event)."""

    t_step: float
    tau_after: float
    tau_before: float = 0.0

    @functools.cached_property
    def kernel_args(self) -> tuple[int, float, float, float, float]:
        return STEP, float(self.t_step), float(self.tau_after), float(self.tau_before), 0.0

    def torque(self, t: float, omega_m: float) -> float:
        return load_torque(*self.kernel_args, t, omega_m)

    def event_times(self) -> tuple[float, ...]:
        return (self.t_step,) if self.tau_after != self.tau_before else ()


@dataclass(frozen=True)
class RampLoad:
    """τ_load = tau_start + slope · (t − t_start) from t_start on (slope in N·m/s), clipped to |τ_load| ≤ tau_limit."""

    slope: float
    t_start: float = 0.0
    tau_start: float = 0.0
    tau_limit: float = float("inf")

    @functools.cached_property
    def kernel_args(self) -> tuple[int, float, float, float, float]:
        return RAMP, float(self.slope), float(self.t_start), float(self.tau_start), float(self.tau_limit)

    def torque(self, t: float, omega_m: float) -> float:
        return load_torque(*self.kernel_args, t, omega_m)

    def event_times(self) -> tuple[float, ...]:
        return ()


@dataclass(frozen=True)
class SpeedProportionalLoad:
    """τ_load = tau_offset + coefficient · ω_m (coefficient in N·m·s/rad; a viscous load)."""

    coefficient: float
    tau_offset: float = 0.0

    @functools.cached_property
    def kernel_args(self) -> tuple[int, float, float, float, float]:
        return SPEED_PROPORTIONAL, float(self.coefficient), float(self.tau_offset), 0.0, 0.0

    def torque(self, t: float, omega_m: float) -> float:
        return load_torque(*self.kernel_args, t, omega_m)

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

    @functools.cached_property
    def kernel_args(self) -> tuple[int, float, float, float, float]:
        return PERIODIC, float(self.amplitude), float(self.frequency_hz), float(self.tau_offset), float(self.t_start)

    def torque(self, t: float, omega_m: float) -> float:
        return load_torque(*self.kernel_args, t, omega_m)

    def event_times(self) -> tuple[float, ...]:
        return ()


LoadProfile = ConstantLoad | StepLoad | RampLoad | SpeedProportionalLoad | PeriodicLoad


@kernel
def load_torque(kind: int, a: float, b: float, c: float, d: float, t: float, omega_m: float) -> float:
    """τ_load(t, ω_m) [N·m] of the profile `kind` with its `kernel_args` (a, b, c, d):

    CONSTANT (τ)                      τ
    STEP (t_step, τ_after, τ_before)  τ_after for t ≥ t_step, else τ_before
    RAMP (slope, t_0, τ_0, limit)     clip(τ_0 + slope (t − t_0) for t ≥ t_0, else τ_0; ±limit)
    SPEED_PROPORTIONAL (k, τ_0)       τ_0 + k ω_m
    PERIODIC (A, f, τ_0, t_0)         τ_0 + A sin(2π f (t − t_0)) for t ≥ t_0, else τ_0
    """
    if kind == CONSTANT:
        return a
    if kind == STEP:
        return b if t >= a else c
    if kind == RAMP:
        tau = c + a * (t - b) if t >= b else c
        return max(-d, min(d, tau))
    if kind == SPEED_PROPORTIONAL:
        return b + a * omega_m
    if t < d:
        return c
    return c + a * math.sin(2.0 * math.pi * b * (t - d))
