"""A controller's search space, read from its gains dataclass: bounds and scale declared beside each gain.

    speed_bandwidth: float = field(default=50.0, metadata={"tune": (10.0, 150.0, "log")})

`low` ≤ gain ≤ `high`, sampled uniformly in log(gain) ("log", needs low > 0) or in the gain itself
("linear"); an `int` field is sampled on the integers.  Fields without a "tune" entry keep the value the
scenario (or the controller's preset) gives them.  The built-ins and plug-ins declare theirs the same way.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from hil.errors import ConfigError

SCALES = ("log", "linear")
#: where a gains class declares a gain's bounds: dataclasses.field(metadata={TUNE_KEY: (low, high, scale)})
TUNE_KEY = "tune"


@dataclass(frozen=True)
class Dimension:
    """One tuned gain: low ≤ value ≤ high, on a log or linear scale, integer for an int field."""

    name: str
    low: float
    high: float
    log: bool
    integer: bool

    def contains(self, value) -> bool:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and self.low <= value <= self.high


def _dimension(gains_cls: type, f: dataclasses.Field) -> Dimension:
    where = f"{gains_cls.__name__}.{f.name}"
    spec = f.metadata[TUNE_KEY]
    if not (isinstance(spec, tuple) and len(spec) == 3 and spec[2] in SCALES
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in spec[:2])):
        raise ConfigError(f"--controller ({where})", f"metadata tune = {spec!r} is not (low, high, 'log' | 'linear')",
                          "docs/tuning.md")
    low, high, scale = float(spec[0]), float(spec[1]), spec[2]
    if not low < high:
        raise ConfigError(f"--controller ({where})", f"tune bounds need low < high, got ({low:g}, {high:g})")
    if scale == "log" and low <= 0.0:
        raise ConfigError(f"--controller ({where})", f"a log scale needs low > 0, got {low:g}", "or use 'linear'")
    kind = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", str(f.type))
    if kind not in ("float", "int"):
        raise ConfigError(f"--controller ({where})", f"only float and int gains can be tuned, this one is {kind}")
    return Dimension(f.name, low, high, scale == "log", kind == "int")


def search_space(name: str, gains_cls: type) -> tuple[Dimension, ...]:
    """The tuned gains of controller `name`, in field order; ConfigError naming --controller when it declares none."""
    space = tuple(_dimension(gains_cls, f) for f in dataclasses.fields(gains_cls) if TUNE_KEY in f.metadata)
    if not space:
        raise ConfigError("--controller", f"controller {name!r} declares no search space: no field of "
                                          f"{gains_cls.__name__} has tune bounds",
                          "declare them beside each tunable gain: field(default=…, metadata={'tune': (low, high, 'log')}); "
                          "docs/tuning.md")
    return space


def distributions(space: tuple[Dimension, ...]) -> dict:
    """The Optuna distributions of `space`, by gain name, in field order."""
    from optuna.distributions import FloatDistribution, IntDistribution

    return {d.name: IntDistribution(int(math.ceil(d.low)), int(math.floor(d.high)), log=d.log) if d.integer
            else FloatDistribution(d.low, d.high, log=d.log) for d in space}
