"""Raw speed set-point profiles ω_sp(t) [rad/s], before the smoothing prefilter.

Every profile is a frozen dataclass with ``value(t_s) -> float``; ``events()`` lists the
times at which the set-point changes abruptly (used to window settling metrics). The equations are
the kernel `setpoint_value` (one source for the Python face and the compiled offline loop,
hil.engine.sil_loop); ``kernel_args`` is the profile as its (kind, a, b, c, d, times, speeds).
"""

from __future__ import annotations

import bisect
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from controllers.compiled import JIT_DISABLED, kernel

#: `setpoint_value`'s kinds
STEP, RAMP, SINE, TABLE = range(4)


def _table(values) -> np.ndarray | tuple[float, ...]:
    """A table column as `setpoint_value` takes it: a float array compiled, a tuple of floats interpreted (indexing a
    tuple from Python costs a fraction of indexing an array)."""
    return tuple(float(v) for v in values) if JIT_DISABLED else np.array(values, dtype=float)


def _bisect_right(a, x: float) -> int:
    """bisect.bisect_right(a, x): the index after the last entry ≤ x of the ascending sequence a."""
    lo, hi = 0, len(a)
    while lo < hi:
        mid = (lo + hi) // 2
        if x < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


#: bisect_right(a, x): bisect.bisect_right itself when interpreted, its algorithm compiled otherwise
bisect_right = bisect.bisect_right if JIT_DISABLED else kernel(_bisect_right)
#: the (times, speeds) of a profile that is not a table
_NO_TABLE = (_table(()), _table(()))


class KernelSetpoint:
    """What every profile shares: ``value``, the kernel with the profile's ``kernel_args`` bound."""

    kernel_args: tuple

    @functools.cached_property
    def value(self) -> Callable[[float], float]:
        """value(t_s [s]) -> ω_sp [rad/s] (`setpoint_value`), one call on the control task's hot path."""
        return functools.partial(setpoint_value, self.kernel_args)


@dataclass(frozen=True)
class StepSetpoint(KernelSetpoint):
    """ω_sp(t) = initial for t < t_step, final afterwards."""

    t_step: float
    initial: float
    final: float

    @functools.cached_property
    def kernel_args(self) -> tuple:
        return (STEP, float(self.t_step), float(self.initial), float(self.final), 0.0, *_NO_TABLE)

    def events(self) -> tuple[tuple[float, float, float], ...]:
        """(time, value before, value after) of each abrupt change."""
        return ((self.t_step, self.initial, self.final),)


@dataclass(frozen=True)
class RampSetpoint(KernelSetpoint):
    """ω_sp rises linearly from `initial` at t_start to `final` at t_end, constant outside."""

    t_start: float
    t_end: float
    initial: float
    final: float

    @functools.cached_property
    def kernel_args(self) -> tuple:
        return (RAMP, float(self.t_start), float(self.t_end), float(self.initial), float(self.final), *_NO_TABLE)

    def events(self) -> tuple[tuple[float, float, float], ...]:
        return ((self.t_start, self.initial, self.final),)


@dataclass(frozen=True)
class SineSetpoint(KernelSetpoint):
    """ω_sp(t) = offset + amplitude · sin(2π f t) for t ≥ t_start, offset before."""

    offset: float
    amplitude: float
    frequency_hz: float
    t_start: float = 0.0

    @functools.cached_property
    def kernel_args(self) -> tuple:
        return (SINE, float(self.offset), float(self.amplitude), float(self.frequency_hz), float(self.t_start),
                *_NO_TABLE)

    def events(self) -> tuple[tuple[float, float, float], ...]:
        return ()


@dataclass(frozen=True)
class TableSetpoint(KernelSetpoint):
    """Piecewise-constant table: ω_sp(t) = speeds[i] for times[i] ≤ t < times[i+1] (speeds[0] before times[0])."""

    times: tuple[float, ...]
    speeds: tuple[float, ...]

    @functools.cached_property
    def kernel_args(self) -> tuple:
        return (TABLE, 0.0, 0.0, 0.0, 0.0, _table(self.times), _table(self.speeds))

    def events(self) -> tuple[tuple[float, float, float], ...]:
        return tuple(
            (self.times[i], self.speeds[i - 1], self.speeds[i]) for i in range(1, len(self.times))
        )


Setpoint = StepSetpoint | RampSetpoint | SineSetpoint | TableSetpoint


@kernel
def setpoint_value(profile: tuple, t_s: float) -> float:
    """ω_sp(t_s) [rad/s] of the profile whose `kernel_args` are (kind, a, b, c, d, times, speeds):

    STEP (t_step, initial, final)            final for t ≥ t_step, else initial
    RAMP (t_0, t_1, initial, final)          initial for t ≤ t_0, final for t ≥ t_1, linear between
    SINE (offset, A, f, t_0)                 offset + A sin(2π f (t − t_0)) for t ≥ t_0, else offset
    TABLE (times, speeds)                    speeds[i] for times[i] ≤ t < times[i+1], speeds[0] before times[0]
    """
    kind, a, b, c, d, times, speeds = profile
    if kind == STEP:
        return c if t_s >= a else b
    if kind == RAMP:
        if t_s <= a:
            return c
        if t_s >= b:
            return d
        return c + (d - c) * (t_s - a) / (b - a)
    if kind == SINE:
        if t_s < d:
            return a
        return a + b * math.sin(2.0 * math.pi * c * (t_s - d))
    i = bisect_right(times, t_s) - 1
    return float(speeds[max(i, 0)])


@kernel
def setpoint_values(profile: tuple, t_s: np.ndarray) -> np.ndarray:
    """`setpoint_value` at every time of `t_s` (NaN where it is not finite): a whole column in one call."""
    out = np.empty(t_s.shape[0])
    for k in range(t_s.shape[0]):
        out[k] = setpoint_value(profile, t_s[k]) if math.isfinite(t_s[k]) else math.nan
    return out


def setpoint_column(setpoint: Setpoint, t_s: np.ndarray) -> np.ndarray:
    """ω_sp at the times t_s [rad/s] (NaN where a time is not finite), one kernel call (`setpoint_values`)."""
    return setpoint_values(setpoint.kernel_args, np.ascontiguousarray(t_s, dtype=float))
