"""Gains as frozen dataclasses, read strictly from a scenario's [controller.<name>] mapping."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, TypeVar

from hil.errors import ConfigError

G = TypeVar("G")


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


def require_below_sample_rate(gains: Any, ts: float, *names: str) -> None:
    """Rates [1/s] that a loop sampled at ts with one sample of delay can carry: rate·ts < 1."""
    for name in names:
        value = getattr(gains, name)
        if value * ts >= 1.0:
            raise GainError(name, f"{value} 1/s is too fast for ts = {ts} s (needs {name}·ts < 1, "
                                  f"i.e. {name} < {1.0 / ts:g}); lower it or shorten run.ts")


def _typed(field: dataclasses.Field, value: Any, key: str) -> Any:
    kind = field.type if isinstance(field.type, str) else field.type.__name__
    if kind == "bool":
        if not isinstance(value, bool):
            raise ConfigError(key, f"must be true or false, got {value!r}")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(key, f"must be an integer, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(key, f"must be a number, got {value!r}")
    return float(value)


def gains_from_mapping(cls: type[G], mapping: Mapping[str, Any], prefix: str) -> G:
    """cls(**mapping) with every key known and typed; errors name `prefix.<key>`."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    values = {}
    for key, value in mapping.items():
        if key not in fields:
            raise ConfigError(f"{prefix}.{key}", "unknown gain", f"known: {', '.join(fields)}")
        values[key] = _typed(fields[key], value, f"{prefix}.{key}")
    try:
        return cls(**values)
    except GainError as exc:
        raise ConfigError(f"{prefix}.{exc.field}", exc.problem) from None
