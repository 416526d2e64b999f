"""Build a controller or the prefilter from a scenario's mappings (errors name the scenario key)."""

from __future__ import annotations

from typing import Any, Mapping

from controllers.foc_backstepping import BacksteppingFoc, BacksteppingFocGains
from controllers.foc_cascade_pi import CascadePiFoc, CascadePiGains
from controllers.gains import GainError, gains_from_mapping
from controllers.prefilter import PrefilterPars, SpeedPrefilter
from hil.errors import ConfigError

#: controller name -> (scenario section under [controller], gains dataclass, controller class)
CONTROLLERS = {
    "backstepping": ("backstepping", BacksteppingFocGains, BacksteppingFoc),
    "cascade-pi": ("cascade_pi", CascadePiGains, CascadePiFoc),
}


def build_controller(name: str, nominal, gains: Mapping[str, Any], ts: float):
    """The FOC controller `name` on the nominal machine with `gains` overriding the defaults.

    Raises ConfigError with key ``controller.<section>.<gain>`` for an unknown or invalid gain.
    """
    if name not in CONTROLLERS:
        raise ConfigError("run.controller", f"unknown controller {name!r}", f"known: {', '.join(CONTROLLERS)}")
    section, gains_cls, controller_cls = CONTROLLERS[name]
    prefix = f"controller.{section}"
    parsed = gains_from_mapping(gains_cls, gains, prefix)
    try:
        parsed.check_sample_period(ts)
    except GainError as exc:
        raise ConfigError(f"{prefix}.{exc.field}", exc.problem) from None
    return controller_cls(nominal, parsed)


def build_prefilter(settings: Mapping[str, Any], ts: float) -> SpeedPrefilter:
    """The speed prefilter from [reference.prefilter] (keys: those of PrefilterPars)."""
    pars = gains_from_mapping(PrefilterPars, settings, "reference.prefilter")
    if pars.bandwidth * ts >= 1.0:
        raise ConfigError("reference.prefilter.bandwidth", f"{pars.bandwidth} rad/s is too fast for ts = {ts} s",
                          f"keep bandwidth·ts < 1, i.e. below {1.0 / ts:g} rad/s")
    return SpeedPrefilter(pars)
