"""Scenario overrides: KEY=VALUE parsing, applying, round-tripping, and `simulate --set` = editing the file."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.commands.main import main
from hil.config.overrides import apply_overrides, format_value, parse_assignment, parse_value
from hil.config.scenario import load_scenario
from hil.errors import ConfigError

ROOT = Path(__file__).resolve().parents[3]
SPEED_STEP = ROOT / "scenarios" / "speed-step.toml"


@pytest.mark.parametrize("text, value", [
    ("1.2", 1.2), ("2048", 2048), ("true", True), ('"cascade-pi"', "cascade-pi"), ("cascade-pi", "cascade-pi"),
    ("encoder", "encoder"), ("[0.0, 0.5]", [0.0, 0.5]), ("{}", {}), ('{ a = 1, b = "x" }', {"a": 1, "b": "x"}),
])
def test_values_are_toml_and_bare_words_are_strings(text, value):
    assert parse_value(text) == value


def test_a_bad_assignment_names_the_option():
    with pytest.raises(ConfigError, match="--set"):
        parse_assignment("machine.deviation.J")
    with pytest.raises(ConfigError, match=r"--set reference.final: '1.2.3' is not a TOML value"):
        parse_assignment("reference.final=1.2.3")
    with pytest.raises(ConfigError, match="not a dotted scenario key"):
        parse_assignment("machine..J=1")


def test_apply_sets_deep_keys_without_touching_the_input():
    data = {"machine": {"deviation": {"J": 1.1}}}
    out = apply_overrides(data, {"machine.deviation.J": 1.2, "plant.sensors.encoder_counts": 2048})
    assert out == {"machine": {"deviation": {"J": 1.2}}, "plant": {"sensors": {"encoder_counts": 2048}}}
    assert data == {"machine": {"deviation": {"J": 1.1}}}
    assert apply_overrides(data, {"machine.deviation": {}}) == {"machine": {"deviation": {}}}


scalars = st.one_of(st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=False, allow_infinity=False),
                    st.text(st.characters(exclude_categories=("Cs",)), max_size=12))
values = st.one_of(scalars, st.lists(scalars, max_size=3),
                   st.dictionaries(st.from_regex(r"[a-z_]{1,6}", fullmatch=True), scalars, max_size=3))


@given(values)
def test_format_value_reads_back_to_the_same_value(value):
    assert parse_value(format_value(value)) == value


def test_an_unknown_key_is_named_by_its_override():
    with pytest.raises(ConfigError, match=r"--set machine.deviaton.J \(machine.deviaton\): unknown key"):
        load_scenario(SPEED_STEP, {"machine.deviaton.J": 1.2})
    with pytest.raises(ConfigError, match=r"--set machine.deviation.J: must be > 0"):
        load_scenario(SPEED_STEP, {"machine.deviation.J": -1.0})


def test_the_scenario_remembers_its_overrides():
    scenario = load_scenario(SPEED_STEP, {"machine.deviation.J": 1.2})
    assert dict(scenario.overrides) == {"machine.deviation.J": 1.2}
    assert scenario.plant.true_pars.J == pytest.approx(1.2 * scenario.plant.nominal.J)


def _report(tmp_path: Path, capsys, name: str, scenario: Path, *options: str) -> dict:
    """simulate's report without what names the input (scenario path, its --set overrides) or times the run."""
    assert main(["simulate", str(scenario), "--json", "--rerun", "off", "--out", str(tmp_path / name), *options]) in (0, 1)
    report = json.loads(capsys.readouterr().out)
    for key in ("scenario", "overrides", "sim_s_per_cpu_s"):
        report.pop(key)
    return report


def test_simulate_set_equals_editing_the_file(tmp_path, capsys):
    text = SPEED_STEP.read_text()
    edited = tmp_path / "edited.toml"
    edited.write_text(text.replace("duration = 2.0", "duration = 0.5").replace("J = 1.1", "J = 1.3")
                      .replace("[load]", "[plant.sensors]\nencoder_counts = 2048\nspeed_source = \"encoder\"\n\n[load]")
                      .replace('controller = "backstepping"', 'controller = "cascade-pi"'))
    by_file = _report(tmp_path, capsys, "file", edited)
    by_set = _report(tmp_path, capsys, "set", SPEED_STEP, "--set", "run.duration=0.5", "--set", "machine.deviation.J=1.3",
                     "--set", "plant.sensors.encoder_counts=2048", "--set", "plant.sensors.speed_source=encoder",
                     "--set", "run.controller=cascade-pi")
    assert by_set == by_file
    # 0.5 s leaves no steady window (the steady-window metrics are null): the encoder shows in the measured speed
    assert by_set["controller"] == "cascade-pi" and by_set["rmse_speed"] > 0.1 and by_set["u_q_ac_rms"] is None
    reports = [json.loads((tmp_path / name / "report.json").read_text())["overrides"] for name in ("file", "set")]
    assert reports == [{}, {"run.duration": 0.5, "machine.deviation.J": 1.3, "plant.sensors.encoder_counts": 2048,
                            "plant.sensors.speed_source": "encoder", "run.controller": "cascade-pi"}]


def test_simulate_with_a_bad_set_key_exits_2_naming_it(tmp_path, capsys):
    rc = main(["simulate", str(SPEED_STEP), "--rerun", "off", "--out", str(tmp_path), "--set", "plant.sensor.encoder_counts=1"])
    assert rc == 2
    assert "--set plant.sensor.encoder_counts" in capsys.readouterr().err
