"""THE controller registry and the builders that turn scenario mappings into typed gains and controllers.

One entry per controller: its name (``run.controller``, ``--controller``), its scenario section under
[controller], its gains dataclass, its class, and the ControllerKind it has on the wire. Every other
list of controllers (argparse choices, the CTRL_STATUS code, SELECT_CONTROLLER) is derived from it.
Errors name the scenario key (``controller.<section>.<gain>``, ``reference.prefilter.<key>``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from controllers.foc_backstepping import BacksteppingFoc, BacksteppingFocGains
from controllers.foc_cascade_pi import CascadePiFoc, CascadePiGains
from controllers.gains import GainError
from controllers.prefilter import PrefilterPars, SpeedPrefilter
from drivers.protocol import ControllerKind
from hil.config.table import dataclass_from_mapping
from hil.errors import ConfigError


@dataclass(frozen=True)
class ControllerEntry:
    """One selectable controller: `name` as users type it, `section` as in [controller.<section>]."""

    name: str
    section: str
    gains_cls: type
    controller_cls: type
    kind: ControllerKind


REGISTRY: dict[str, ControllerEntry] = {
    e.name: e for e in (
        ControllerEntry("backstepping", "backstepping", BacksteppingFocGains, BacksteppingFoc, ControllerKind.BACKSTEPPING),
        ControllerEntry("cascade-pi", "cascade_pi", CascadePiGains, CascadePiFoc, ControllerKind.CASCADE_PI),
    )
}
#: the controller names, in registry order (argparse choices, `simulate --compare`)
CONTROLLERS: tuple[str, ...] = tuple(REGISTRY)
#: wire code (CTRL_STATUS.controller, HOST_COMMAND SELECT_CONTROLLER) → name, and back
CONTROLLER_OF_KIND: dict[ControllerKind, str] = {e.kind: e.name for e in REGISTRY.values()}
KIND_OF_CONTROLLER: dict[str, ControllerKind] = {e.name: e.kind for e in REGISTRY.values()}
#: [controller.<section>] → name
CONTROLLER_OF_SECTION: dict[str, str] = {e.section: e.name for e in REGISTRY.values()}


def entry(name: str) -> ControllerEntry:
    """The registry entry of `name`; ConfigError naming run.controller when there is none."""
    try:
        return REGISTRY[name]
    except KeyError:
        raise ConfigError("run.controller", f"unknown controller {name!r}", f"known: {', '.join(CONTROLLERS)}") from None


def parse_gains(name: str, gains: Mapping[str, Any], ts: float):
    """The gains dataclass of controller `name`: defaults overridden by `gains`, checked against `ts`.

    Raises ConfigError with key ``controller.<section>.<gain>`` for an unknown or invalid gain.
    """
    e = entry(name)
    prefix = f"controller.{e.section}"
    parsed = dataclass_from_mapping(e.gains_cls, gains, prefix)
    try:
        parsed.check_sample_period(ts)
    except GainError as exc:
        raise ConfigError(f"{prefix}.{exc.field}", exc.problem) from None
    return parsed


def controller_from_gains(name: str, nominal, gains):
    """A fresh FOC controller `name` on the nominal machine with already parsed `gains`."""
    return entry(name).controller_cls(nominal, gains)


def build_controller(name: str, nominal, gains: Mapping[str, Any], ts: float):
    """The FOC controller `name` on the nominal machine with the mapping `gains` overriding the defaults."""
    return controller_from_gains(name, nominal, parse_gains(name, gains, ts))


def parse_prefilter(settings: Mapping[str, Any], ts: float) -> PrefilterPars:
    """[reference.prefilter] (keys: those of PrefilterPars), with bandwidth·ts < 1."""
    pars = dataclass_from_mapping(PrefilterPars, settings, "reference.prefilter")
    if pars.bandwidth * ts >= 1.0:
        raise ConfigError("reference.prefilter.bandwidth", f"{pars.bandwidth} rad/s is too fast for ts = {ts} s",
                          f"keep bandwidth·ts < 1, i.e. below {1.0 / ts:g} rad/s")
    return pars


def build_prefilter(settings: Mapping[str, Any], ts: float) -> SpeedPrefilter:
    """The speed prefilter from the [reference.prefilter] mapping."""
    return SpeedPrefilter(parse_prefilter(settings, ts))
