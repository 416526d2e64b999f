"""THE controller registry and the builders that turn scenario mappings into typed gains and controllers.

One entry per controller: its name (``run.controller``, ``--controller``), its scenario section under
[controller], its gains dataclass, its class, the ControllerKind it has on the wire, and its preset:
the gains it changes from the dataclass defaults (a section's gains override the preset).  Every
other list of controllers (argparse choices, the CTRL_STATUS code, SELECT_CONTROLLER) is derived
from it.  Several entries share a kind (a preset of the same law): on the wire a kind selects the
first entry of that kind.  Errors name the scenario key (``controller.<section>.<gain>``,
``reference.prefilter.<key>``).

Presets (docs/controller.md §6, §7):

- ``backstepping``        the law with its engineering additions, as tuned on campaigns/robustness.toml
- ``backstepping-paper``  the paper's law alone (no observers, no speed estimator, c = 1, one ε floor)
                          with only what a sampled inverter needs (control-law.md §5)
- ``backstepping-v1``     the defaults shipped before issue #12 (both disturbance observers, measured speed)
- ``cascade-pi``          the cascaded PI tuned by bandwidth separation (docs/controller.md §7)
- ``cascade-pi-slow``     the cascaded PI shipped before issue #12 (20-rad/s speed loop, measured speed)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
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
    preset: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))


#: the gains of the law shipped before issue #12: the paper's law plus both disturbance observers, on the
#: measured speed (every gain whose default changed since, at its old value)
BACKSTEPPING_V1 = MappingProxyType({
    "k1": 20.0, "nonlinear_damping": 0.0, "w1": 1.0, "d1": 1.0, "eps_floor_1": 0.5, "cross_term_weight": 1.0, "sigma": 0.0,
    "decoupling_feedback": 1.0, "advance_margin": 0.0, "speed_estimator": False,
})
#: the paper's law alone: v1 without the observers
BACKSTEPPING_PAPER = MappingProxyType({**BACKSTEPPING_V1, "observer": False, "current_observer": False})
#: the cascaded PI shipped before issue #12
CASCADE_PI_SLOW = MappingProxyType({
    "speed_bandwidth": 20.0, "decoupling_feedback": 1.0, "advance_margin": 0.0, "speed_estimator": False,
})

REGISTRY: dict[str, ControllerEntry] = {
    e.name: e for e in (
        ControllerEntry("backstepping", "backstepping", BacksteppingFocGains, BacksteppingFoc, ControllerKind.BACKSTEPPING),
        ControllerEntry("cascade-pi", "cascade_pi", CascadePiGains, CascadePiFoc, ControllerKind.CASCADE_PI),
        ControllerEntry("backstepping-paper", "backstepping_paper", BacksteppingFocGains, BacksteppingFoc,
                        ControllerKind.BACKSTEPPING, BACKSTEPPING_PAPER),
        ControllerEntry("backstepping-v1", "backstepping_v1", BacksteppingFocGains, BacksteppingFoc,
                        ControllerKind.BACKSTEPPING, BACKSTEPPING_V1),
        ControllerEntry("cascade-pi-slow", "cascade_pi_slow", CascadePiGains, CascadePiFoc,
                        ControllerKind.CASCADE_PI, CASCADE_PI_SLOW),
    )
}
#: the controller names, in registry order (argparse choices, `simulate --compare`)
CONTROLLERS: tuple[str, ...] = tuple(REGISTRY)
#: wire code (CTRL_STATUS.controller, HOST_COMMAND SELECT_CONTROLLER) → the first name of that kind, and back
CONTROLLER_OF_KIND: dict[ControllerKind, str] = {e.kind: e.name for e in reversed(REGISTRY.values())}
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
    parsed = dataclass_from_mapping(e.gains_cls, {**e.preset, **gains}, prefix)
    try:
        parsed.check_sample_period(ts)
    except GainError as exc:
        raise ConfigError(f"{prefix}.{exc.field}", exc.problem) from None
    return parsed


def controller_notes(name: str, gains) -> tuple[str, ...]:
    """Warnings a report of controller `name` with parsed `gains` carries ("notes"), empty when none apply.

    The backstepping law's load rejection comes from its disturbance observers (docs/controller.md
    §5): without them a report says so.
    """
    if entry(name).gains_cls is not BacksteppingFocGains:
        return ()
    notes = []
    if not gains.observer and not gains.current_observer:
        notes.append("both disturbance observers are off: the paper's law alone, which leaves a steady speed "
                     "error under load (4-8 rad/s at rated load, docs/controller.md §5)")
    elif not gains.observer:
        notes.append("the speed-layer disturbance estimate is off: the law has no integral action on the load "
                     "(docs/controller.md §5)")
    elif not gains.current_observer:
        notes.append("the current-layer disturbance observer is off: the back-EMF and resistance errors of the "
                     "nominal model stay uncompensated (docs/controller.md §5)")
    return tuple(notes)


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
