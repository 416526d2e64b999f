"""Checks for gain dataclasses (frozen, validated in __post_init__); GainError names the field.

Reading gains from a scenario mapping is the configuration layer's job (hil.config.table.dataclass_from_mapping)."""

from __future__ import annotations

import math
from typing import Any


class GainError(ValueError):
    """An invalid gain; `field` names the dataclass field."""

    def __init__(self, field: str, problem: str) -> None:
        self.field = field
        self.problem = problem
        super().__init__(f"{field}: {problem}")


def require_positive(gains: Any, *names: str) -> None:
    """Each named field must be a finite number > 0."""
    for name in names:
        value = getattr(gains, name)
        if not (math.isfinite(value) and value > 0.0):
            raise GainError(name, f"must be a finite number > 0, got {value!r}")


def require_non_negative(gains: Any, *names: str) -> None:
    """Each named field must be >= 0 (+inf allowed: no bound)."""
    for name in names:
        value = getattr(gains, name)
        if not value >= 0.0:
            raise GainError(name, f"must be >= 0, got {value!r}")


def require_fraction(gains: Any, *names: str) -> None:
    """Each named field must lie in [0, 1]."""
    for name in names:
        value = getattr(gains, name)
        if not 0.0 <= value <= 1.0:
            raise GainError(name, f"must be in [0, 1], got {value!r}")


def require_below_sample_rate(gains: Any, ts: float, *names: str) -> None:
    """Rates [1/s] that a loop sampled at ts with one sample of delay can carry: rate·ts < 1."""
    for name in names:
        value = getattr(gains, name)
        if value * ts >= 1.0:
            raise GainError(name, f"{value} 1/s is too fast for ts = {ts} s (needs {name}·ts < 1, "
                                  f"i.e. {name} < {1.0 / ts:g}); lower it or shorten run.ts")
