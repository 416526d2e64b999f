"""Raw speed set-point profiles ω_sp(t) [rad/s], before the smoothing prefilter.

Every profile is a frozen dataclass with ``value(t_s) -> float``; ``events()`` lists the
times at which the set-point changes abruptly (used to window settling metrics).
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class StepSetpoint:
    """ω_sp(t) = initial for t < t_step, final afterwards."""

    t_step: float
    initial: float
    final: float

    def value(self, t_s: float) -> float:
        return self.final if t_s >= self.t_step else self.initial

    def events(self) -> tuple[tuple[float, float, float], ...]:
        """(time, value before, value after) of each abrupt change."""
        return ((self.t_step, self.initial, self.final),)


@dataclass(frozen=True)
class RampSetpoint:
    """ω_sp rises linearly from `initial` at t_start to `final` at t_end, constant outside."""

    t_start: float
    t_end: float
    initial: float
    final: float

    def value(self, t_s: float) -> float:
        if t_s <= self.t_start:
            return self.initial
        if t_s >= self.t_end:
            return self.final
        return self.initial + (self.final - self.initial) * (t_s - self.t_start) / (self.t_end - self.t_start)

    def events(self) -> tuple[tuple[float, float, float], ...]:
        return ((self.t_start, self.initial, self.final),)


@dataclass(frozen=True)
class SineSetpoint:
    """ω_sp(t) = offset + amplitude · sin(2π f t) for t ≥ t_start, offset before."""

    offset: float
    amplitude: float
    frequency_hz: float
    t_start: float = 0.0

    def value(self, t_s: float) -> float:
        if t_s < self.t_start:
            return self.offset
        return self.offset + self.amplitude * math.sin(2.0 * math.pi * self.frequency_hz * (t_s - self.t_start))

    def events(self) -> tuple[tuple[float, float, float], ...]:
        return ()


@dataclass(frozen=True)
class TableSetpoint:
    """Piecewise-constant table: ω_sp(t) = speeds[i] for times[i] ≤ t < times[i+1] (speeds[0] before times[0])."""

    times: tuple[float, ...]
    speeds: tuple[float, ...]

    def value(self, t_s: float) -> float:
        i = bisect.bisect_right(self.times, t_s) - 1
        return self.speeds[max(i, 0)]

    def events(self) -> tuple[tuple[float, float, float], ...]:
        return tuple(
            (self.times[i], self.speeds[i - 1], self.speeds[i]) for i in range(1, len(self.times))
        )


Setpoint = StepSetpoint | RampSetpoint | SineSetpoint | TableSetpoint
