"""Scenario files: the shipped ones load, bad ones fail naming the key, before anything starts."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from hil.errors import ConfigError
from hil.config.scenario import load_scenario, parse_scenario

ROOT = Path(__file__).resolve().parents[3]
SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))


def _base() -> dict:
    return tomllib.loads((ROOT / "scenarios" / "speed-step.toml").read_text())


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_shipped_scenarios_load(path):
    scenario = load_scenario(path)
    assert scenario.run.n_ticks >= 10


def test_speed_step_is_the_issue_scenario():
    s = load_scenario(ROOT / "scenarios" / "speed-step.toml")
    assert (s.run.duration_s, s.run.ts_s) == (2.0, 0.001)
    assert s.setpoint.value(0.0999) == 0.0 and s.setpoint.value(0.1) == 100.0
    assert s.plant.load.torque(0.99, 0.0) == 0.0 and s.plant.load.torque(1.0, 0.0) == 14.0
    ratios = {f: getattr(s.plant.true_pars, f) / getattr(s.plant.nominal, f) for f in ("R_s", "L_d", "L_q", "psi_f", "J")}
    assert all(abs(abs(r - 1.0) - 0.1) < 1e-12 for r in ratios.values())


def _mutate(path: list[str], value):
    data = _base()
    table = data
    for key in path[:-1]:
        table = table.setdefault(key, {})
    if value is KeyError:
        del table[path[-1]]
    else:
        table[path[-1]] = value
    return data


@pytest.mark.parametrize("path, value, key", [
    (["run", "durration"], 2.0, "run.durration"),
    (["run", "ts"], "fast", "run.ts"),
    (["run", "ts"], 0.5, "run.ts"),
    (["run", "controller"], "pid", "run.controller"),
    (["reference", "final"], KeyError, "reference.final"),
    (["reference", "profile"], "square", "reference.profile"),
    (["machine", "L_d"], -0.036, "machine.L_d"),
    (["machine", "deviation", "L_q"], -1.0, "machine.deviation.L_q"),
    (["load", "torque_after"], "much", "load.torque_after"),
    (["faults", "frame_loss"], 1.5, "faults.frame_loss"),
    (["criteria", "max_happiness"], 1.0, "criteria.max_happiness"),
    (["controller", "backstepping", "k9"], 1.0, "controller.backstepping.k9"),
    (["controller", "backstepping", "k1"], -1.0, "controller.backstepping.k1"),
])
def test_bad_values_name_their_key(path, value, key):
    with pytest.raises(ConfigError) as err:
        parse_scenario(_mutate(path, value))
    assert key in str(err.value)


def test_cli_reports_bad_scenario_without_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "scenarios" / "speed-step.toml").read_text().replace("[load]", "[load]\nfoo = 1"))
    for command in ("simulate", "up"):
        proc = subprocess.run([sys.executable, "-m", "hil.commands.main", command, str(bad)], capture_output=True,
                              text=True, cwd=ROOT, timeout=60)
        assert proc.returncode == 2, proc.stderr
        assert "load.foo" in proc.stderr and "Traceback" not in proc.stderr
    missing = subprocess.run([sys.executable, "-m", "hil.commands.main", "simulate", str(tmp_path / "nope.toml")],
                             capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert missing.returncode == 2 and "no such file" in missing.stderr


TRIPPING = """
[run]
duration = 0.6
ts = 0.001
controller = "backstepping"

[reference]
profile = "table"
times = [0.0, 0.2]
speeds = [0.0, 400.0]

[controller.backstepping]     # the law shipped before issue #12 (preset backstepping-v1), without ζ_1
k1 = 20.0
nonlinear_damping = 0.0
eps_floor_1 = 0.5
cross_term_weight = 1.0
sigma = 0.0
decoupling_feedback = 1.0
advance_margin_s = 0.0
speed_estimator = false
saturation_compensation = false
"""


def test_a_plant_trip_fails_simulate_and_up_alike_with_exit_3(tmp_path):
    """No [criteria] at all: the over-current trip alone must fail the run, offline as over the bus."""
    scenario = tmp_path / "trip.toml"
    scenario.write_text(TRIPPING)
    for command, extra in (("simulate", []), ("up", ["--no-progress"])):
        proc = subprocess.run([sys.executable, "-m", "hil.commands.main", command, str(scenario), "--json", "--rerun", "off",
                               "--out", str(tmp_path / command), *extra],
                              capture_output=True, text=True, cwd=ROOT, timeout=120)
        assert proc.returncode == 3, (command, proc.stderr)
        report = json.loads(proc.stdout)
        assert report["passed"] is False and report["failures"] == []
        assert any("over_current" in f or "OVERCURRENT" in f for f in report["faults"]), report["faults"]


def test_a_toml_nested_100000_deep_is_bad_input_not_a_traceback(tmp_path):
    # issue #20: 100 000-deep nesting crashed the loader with RecursionError
    path = tmp_path / "deep.toml"
    path.write_text("x = " + "[" * 100_000 + "]" * 100_000 + "\n")
    with pytest.raises(ConfigError, match="nested too deeply"):
        load_scenario(path)
