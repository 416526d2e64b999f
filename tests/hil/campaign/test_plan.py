"""Campaign files: axes, groups, Monte Carlo draws, cell ids, and errors that name the key before anything runs."""

from __future__ import annotations

import shlex
from pathlib import Path

import pytest

from hil.campaign.cell import METRICS
from hil.campaign.cells import plan_campaign
from hil.campaign.report import rerun_command
from hil.campaign.spec import load_campaign
from hil.commands.main import main
from hil.config.overrides import parse_assignment
from hil.config.scenario import load_scenario
from hil.errors import ConfigError

ROOT = Path(__file__).resolve().parents[3]
BASE = ROOT / "scenarios" / "speed-step.toml"


def _campaign(tmp_path: Path, body: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'[campaign]\nscenario = "{BASE}"\n{body}')
    return path


def _plan(tmp_path: Path, body: str, lockstep: bool = False):
    return plan_campaign(load_campaign(_campaign(tmp_path, body), METRICS), lockstep)


def test_the_shipped_campaigns_plan():
    quick = plan_campaign(load_campaign(ROOT / "campaigns" / "quick.toml", METRICS))
    assert 20 <= len(quick.cells) <= 60
    robustness = plan_campaign(load_campaign(ROOT / "campaigns" / "robustness.toml", METRICS))
    assert len(robustness.cells) > len(quick.cells)


def test_a_grid_is_the_full_factorial_last_axis_fastest(tmp_path):
    plan = _plan(tmp_path, '[grid]\n"machine.deviation.J" = [0.8, 1.2]\n"run.controller" = ["backstepping", "cascade-pi"]\n')
    assert [dict(c.params) for c in plan.cells] == [
        {"machine.deviation.J": 0.8, "run.controller": "backstepping"},
        {"machine.deviation.J": 0.8, "run.controller": "cascade-pi"},
        {"machine.deviation.J": 1.2, "run.controller": "backstepping"},
        {"machine.deviation.J": 1.2, "run.controller": "cascade-pi"},
    ]
    assert len({c.cell_id for c in plan.cells}) == 4


def test_a_named_axis_sets_several_keys_per_level(tmp_path):
    plan = _plan(tmp_path, '[grid.encoder]\nideal = {}\n"2048" = { "plant.sensors.encoder_counts" = 2048, '
                           '"plant.sensors.speed_source" = "encoder" }\n')
    assert [c.params["encoder"] for c in plan.cells] == ["ideal", "2048"]
    assert dict(plan.cells[1].overrides) == {"plant.sensors.encoder_counts": 2048, "plant.sensors.speed_source": "encoder"}


def test_monte_carlo_draws_are_seeded_and_within_their_laws(tmp_path):
    body = (
        '[random]\nsamples = 8\n"machine.deviation.R_s" = { uniform = [0.8, 1.2] }\n'
        '"machine.deviation.J" = { normal = [1.0, 0.5], min = 0.5, max = 1.5 }\n"run.seed" = { integers = [1, 3] }\n')
    first, second = _plan(tmp_path, body), _plan(tmp_path, body)
    assert [c.params for c in first.cells] == [c.params for c in second.cells]
    assert all(0.8 <= c.params["machine.deviation.R_s"] < 1.2 for c in first.cells)
    assert all(0.5 <= c.params["machine.deviation.J"] <= 1.5 for c in first.cells)
    assert {c.params["run.seed"] for c in first.cells} <= {1, 2, 3}
    reseeded = plan_campaign(load_campaign(_campaign(tmp_path, body.replace("[random]", "seed = 2\n[random]"), "d.toml"),
                                           METRICS))
    assert [c.params for c in reseeded.cells] != [c.params for c in first.cells]


def test_groups_union_their_cells_and_share_the_nominal_one(tmp_path):
    plan = _plan(tmp_path, '[grid]\n"run.controller" = ["backstepping"]\n'
                           '[[group]]\nname = "J"\n[group.grid]\n"machine.deviation.J" = [0.8, 1.1]\n'
                           '[[group]]\nname = "R"\n[group.grid]\n"machine.deviation.R_s" = [1.1, 1.2]\n')
    assert len(plan.cells) == 3 and plan.duplicates == 1   # J = 1.1 and R_s = 1.1 are the base file's values
    shared = [c for c in plan.cells if len(c.groups) == 2]
    assert len(shared) == 1 and shared[0].groups == ("J", "R")


def test_cell_ids_depend_on_the_resolved_scenario_and_the_engine(tmp_path):
    plan = _plan(tmp_path, '[grid]\n"machine.deviation.J" = [1.1, 1.10000000001]\n')
    assert plan.cells[0].cell_id != plan.cells[1].cell_id
    lockstep = _plan(tmp_path, '[grid]\n"machine.deviation.J" = [1.1, 1.10000000001]\n', lockstep=True)
    assert plan.cells[0].cell_id != lockstep.cells[0].cell_id


def test_the_rerun_command_resolves_to_the_cell(tmp_path):
    plan = _plan(tmp_path, '[set]\n"run.duration" = 0.5\n[grid]\n"machine.deviation" = [{ J = 1.3 }]\n'
                           '"run.controller" = ["cascade-pi"]\n')
    cell = plan.cells[0]
    command = shlex.split(rerun_command(plan, cell))
    assert command[:2] == ["pmsm-bench", "simulate"] and Path(command[2]).resolve() == BASE
    sets = dict(parse_assignment(a) for a in command[4::2])
    assert set(command[3::2]) == {"--set"} and sets == dict(cell.overrides)
    assert load_scenario(BASE, sets).plant.true_pars.J == pytest.approx(1.3 * load_scenario(BASE).plant.nominal.J)


@pytest.mark.parametrize("body, key", [
    ('[grid]\n"machine.deviaton.J" = [0.8]\n', 'grid "machine.deviaton.J": machine.deviaton.J = 0.8'),
    ('[grid]\n"machine.deviation.J" = [0.8, -1.0]\n', 'grid "machine.deviation.J": machine.deviation.J = -1.0'),
    ('[set]\n"plant.sensors.encoder_count" = 2048\n', '[set]: plant.sensors.encoder_count = 2048'),
    ('[random]\nsamples = 2\n"reference.finale" = { uniform = [1, 2] }\n', 'random "reference.finale" sample 0'),
])
def test_a_bad_axis_key_is_named(tmp_path, body, key):
    with pytest.raises(ConfigError, match=f"^{str(tmp_path / 'c.toml')}: " + key.replace(".", r"\.").replace("[", r"\[")
                       .replace("]", r"\]")):
        _plan(tmp_path, body)


@pytest.mark.parametrize("body, message", [
    ('[grid]\n"a..b" = [1]\n', "not a dotted scenario key"),
    ('[random]\n"run.seed" = { integers = [1, 3] }\n', "has random keys but no samples"),
    ('[random]\nsamples = 2\n"run.seed" = { gauss = [1, 3] }\n', "needs exactly one law"),
    ('[report]\nrank_by = "speed"\n', "unknown metric 'speed'"),
    ('[grid]\n"run.seed" = [1]\n[[report.heatmap]]\nx = "run.seed"\ny = "J"\n', "'J' is not a grid axis"),
    ('[grid]\n"run.seed" = [1]\n[[group]]\nname = "g"\n[group.grid]\n"run.seed" = [2]\n', "is an axis twice"),
    ('[grids]\n', "grids: unknown key"),
])
def test_bad_campaign_keys_are_named(tmp_path, body, message):
    with pytest.raises(ConfigError, match=message):
        _plan(tmp_path, body)


def test_the_command_exits_2_before_any_cell_runs(tmp_path, capsys):
    path = _campaign(tmp_path, '[grid]\n"run.controller" = ["backstepping"]\n"machine.deviation.Jay" = [1.0]\n')
    out = tmp_path / "out"
    assert main(["campaign", str(path), "--out", str(out), "--workers", "1"]) == 2
    assert 'grid "machine.deviation.Jay"' in capsys.readouterr().err
    assert not out.exists()


def test_an_axis_applies_after_the_set_that_it_overrides(tmp_path):
    plan = _plan(tmp_path, '[set]\n"machine.deviation" = { J = 1.0 }\n"machine.deviation.R_s" = 1.0\n'
                           '[grid]\n"machine.deviation" = [{ J = 1.3 }]\n')
    overrides = plan.cells[0].overrides
    assert list(overrides) == ["machine.deviation.R_s", "machine.deviation"]
    scenario = load_scenario(BASE, dict(overrides))
    assert scenario.plant.true_pars.J == pytest.approx(1.3 * scenario.plant.nominal.J)


def test_set_options_apply_after_the_files_set_and_before_its_axes(tmp_path, capsys):
    path = _campaign(tmp_path, '[set]\n"run.duration" = 1.0\n"reference.final" = 50.0\n'
                               '[grid]\n"reference.final" = [60.0, 70.0]\n')
    assert main(["campaign", str(path), "--dry-run", "--set", "run.duration=0.5", "--set", "reference.final=10.0"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and all("--set run.duration=0.5" in line and "run.duration=1.0" not in line for line in lines)
    assert ["reference.final=60.0" in lines[0], "reference.final=70.0" in lines[1]] == [True, True]
    assert main(["campaign", str(path), "--dry-run", "--set", "controller.cascade_pi.speed_bandwith=1.0"]) == 2
    assert "controller.cascade_pi.speed_bandwith" in capsys.readouterr().err
