"""The controller registry beyond the built-ins (hil.config.controllers, controllers/api.py): installed
plug-ins by entry-point name, classes by package.module:Class, their gains from [controller.<section>]
with the built-ins' errors, and the API's rules enforced with a message naming what is wrong."""

from __future__ import annotations

import dataclasses
from importlib import metadata

import pytest

from controllers.api import API_VERSION, check_controller_class
from controllers.foc_backstepping import BacksteppingFoc
from controllers.foc_cascade_pi import CascadePiFoc
from drivers.protocol import ControllerKind
from hil.config.controllers import (ENTRY_POINT_GROUP, REGISTRY, controller_identity, controller_of_section, entry,
                                    known_controllers, parse_gains)
from hil.config.overrides import OverrideError
from hil.config.scenario import load_scenario
from hil.errors import ConfigError

SPEED_STEP = "scenarios/speed-step.toml"
EXAMPLE = "active-damping-pi"
LAWS = "tests.support.plugin_laws"


@pytest.fixture(scope="module", autouse=True)
def example_installed():
    names = [ep.name for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)]
    assert EXAMPLE in names, ("the example plug-in is not installed in this venv: "
                              ".venv/bin/pip install -e examples/pmsm-bench-example-law (.ci/setup does it)")


def _error(overrides: dict) -> OverrideError:
    with pytest.raises(OverrideError) as info:
        load_scenario(SPEED_STEP, overrides)
    return info.value


def test_an_installed_plug_in_is_known_by_its_entry_point_name_with_its_distributions_version():
    assert EXAMPLE in known_controllers() and controller_of_section("active_damping_pi") == EXAMPLE
    e = entry(EXAMPLE)
    assert e.kind is ControllerKind.PLUGIN and e.controller_cls.__module__ == "pmsm_example_law.law"
    assert controller_identity(EXAMPLE) == {
        "name": EXAMPLE, "version": metadata.version("pmsm-bench-example-law"), "origin": "entry point",
        "source": "pmsm-bench-example-law", "api_version": API_VERSION, "wire_kind": "PLUGIN"}


def test_the_built_ins_pass_the_same_api_check_and_keep_their_wire_codes():
    for cls in (BacksteppingFoc, CascadePiFoc):
        assert check_controller_class(cls) is None
    assert {e.controller_cls for e in REGISTRY.values()} == {BacksteppingFoc, CascadePiFoc}
    assert controller_identity("cascade-pi")["origin"] == "built-in"
    assert controller_identity("backstepping-paper")["wire_kind"] == "BACKSTEPPING"


def test_a_plug_ins_gains_come_from_its_section_through_its_dataclass():
    scenario = load_scenario(SPEED_STEP, {"run.controller": EXAMPLE,
                                          "controller.active_damping_pi.speed_bandwidth": 30})
    gains = scenario.gains[EXAMPLE]
    assert type(gains).__name__ == "ActiveDampingPiGains" and gains.speed_bandwidth == 30.0
    assert dataclasses.replace(gains, speed_bandwidth=40.0) == parse_gains(EXAMPLE, {}, 1e-3)


def test_a_plug_ins_bad_gains_get_the_dotted_key_and_did_you_mean():
    err = _error({"controller.active_damping_pi.speed_bandwith": 30})
    assert err.key == "--set controller.active_damping_pi.speed_bandwith"
    assert "did you mean 'controller.active_damping_pi.speed_bandwidth'" in str(err)
    err = _error({"controller.active_damping_pi.speed_bandwidth": 100})  # its own __post_init__ rule
    assert "speed_bandwidth" in err.key and "current_bandwidth / 4 = 75" in str(err)
    err = _error({"controller.active_damping_pi.current_bandwidth": 2000})  # its check_sample_period
    assert err.key.endswith("controller.active_damping_pi.current_bandwidth") and "ts = 0.001" in str(err)
    err = _error({"controller.active_dampng_pi.speed_bandwidth": 30})
    assert "unknown controller" in str(err) and "did you mean 'controller.active_damping_pi'" in str(err)
    err = _error({"controller.active_damping_pi.delay_samples": 1.5})
    assert "must be an integer" in str(err)


def test_an_unknown_name_says_what_it_resembles_and_what_is_known():
    err = _error({"run.controller": "active-damping-pl"})
    assert err.key == "--set run.controller" and "did you mean 'active-damping-pi'" in str(err)
    assert "backstepping, cascade-pi" in str(err) and "package.module:Class" in str(err)


def test_a_class_by_module_path_runs_with_its_own_section_and_version():
    name = f"{LAWS}:RenamedCascade"
    scenario = load_scenario(SPEED_STEP, {"run.controller": name, "controller.renamed_cascade.speed_bandwidth": 30})
    assert scenario.gains[name].speed_bandwidth == 30.0
    assert controller_identity(name) == {"name": name, "version": "2.3", "origin": "module path", "source": LAWS,
                                         "api_version": API_VERSION, "wire_kind": "PLUGIN"}


@pytest.mark.parametrize("target, words", [
    (f"{LAWS}:FutureApi", f"API_VERSION = {API_VERSION + 1}; this bench speaks controller API {API_VERSION}"),
    (f"{LAWS}:NeedsAGain", "every gain of GainsWithoutDefault needs a default; k has none"),
    (f"{LAWS}:Nope", "has no 'Nope'"),
    ("tests.support.no_such_module:X", "cannot import 'tests.support.no_such_module'"),
])
def test_a_class_that_breaks_the_api_is_refused_naming_the_rule(target, words):
    err = _error({"run.controller": target})
    assert err.key == "--set run.controller" and words in str(err)


def test_an_instance_without_signals_is_refused_when_built():
    scenario = load_scenario(SPEED_STEP, {"run.controller": f"{LAWS}:NoSignals"})
    from hil.engine.control_task import ControlTask

    with pytest.raises(ConfigError, match="FocSignals"):
        ControlTask(scenario)


def test_with_controller_selects_a_plug_in_and_names_the_option_on_error():
    scenario = load_scenario(SPEED_STEP).with_controller(EXAMPLE)
    assert scenario.run.controller == EXAMPLE and EXAMPLE in scenario.gains
    with pytest.raises(ConfigError) as info:
        load_scenario(SPEED_STEP).with_controller("cascade-py")
    assert info.value.key == "--controller" and "did you mean 'cascade-pi'" in str(info.value)


def test_a_plug_in_that_fails_to_import_is_named_with_its_package(monkeypatch):
    import hil.config.controllers as registry

    broken = metadata.EntryPoint("broken-law", "no_such_package.law:Law", ENTRY_POINT_GROUP)
    monkeypatch.setattr(registry, "entry_points", lambda: {"broken-law": broken})
    registry._resolve.cache_clear()
    try:
        with pytest.raises(ConfigError) as info:
            entry("broken-law")
        assert info.value.key == "run.controller"
        assert "plug-in 'broken-law' (entry point no_such_package.law:Law" in str(info.value)
        assert "ModuleNotFoundError" in str(info.value) and "reinstall" in str(info.value)
        assert entry("cascade-pi").origin == "built-in"  # the built-ins do not depend on it
    finally:
        registry._resolve.cache_clear()
