"""Input that used to be accepted though wrong, or refused pointing the wrong way: each now exits 2 with a line
naming what is wrong and what to do, and leaves nothing behind."""

from __future__ import annotations

import json
from pathlib import Path

from hil.commands import status
from hil.commands.main import main

ROOT = Path(__file__).resolve().parents[3]
SCENARIO = ROOT / "scenarios" / "speed-step.toml"
SHORT = ["--rerun", "off", "--no-progress", "--set", "run.duration=0.05"]


def test_a_misspelt_section_is_named_with_the_one_meant(tmp_path, capsys):
    typo = tmp_path / "typo.toml"
    typo.write_text(SCENARIO.read_text().replace("[reference]", "[refrence]"))
    assert main(["simulate", str(typo), *SHORT, "--out", str(tmp_path / "run")]) == status.BAD_INPUT
    err = capsys.readouterr().err
    assert "refrence: unknown section (did you mean [reference]?)" in err and "missing value" not in err


def test_a_misspelt_campaign_section_is_named_not_reported_as_a_missing_scenario_key(tmp_path, capsys):
    campaign = tmp_path / "c.toml"
    campaign.write_text(f'[campain]\nscenario = "{SCENARIO}"\n')
    assert main(["campaign", str(campaign), "--out", str(tmp_path / "out")]) == status.BAD_INPUT
    err = capsys.readouterr().err
    assert "campain: unknown section (did you mean [campaign]?)" in err and "scenario file" not in err


def test_a_scenario_with_a_byte_order_mark_reads_as_without(tmp_path, capsys):
    bom = tmp_path / "bom.toml"
    bom.write_bytes(b"\xef\xbb\xbf" + SCENARIO.read_bytes())
    code = main(["simulate", str(bom), *SHORT, "--json", "--out", str(tmp_path / "run")])
    assert code in (status.PASSED, status.FAILED)
    assert json.loads(capsys.readouterr().out)["scenario"] == str(bom)


def test_a_recording_in_a_missing_directory_is_refused_and_nothing_is_made(tmp_path, capsys):
    target = tmp_path / "no" / "such" / "r.rrd"
    code = main(["simulate", str(SCENARIO), "--no-progress", "--rerun", f"save={target}", "--out", str(tmp_path / "run")])
    assert code == status.BAD_INPUT
    assert f"directory {target.parent} does not exist" in capsys.readouterr().err
    assert not (tmp_path / "no").exists()


def test_resume_without_out_is_refused_instead_of_rerunning_everything(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["campaign", str(ROOT / "campaigns" / "quick.toml"), "--resume"]) == status.BAD_INPUT
    err = capsys.readouterr().err
    assert "--resume" in err and "add --out DIR" in err
    assert not (tmp_path / "runs").exists()


def test_a_second_run_into_the_same_out_folder_is_refused(tmp_path, capsys):
    out = tmp_path / "o"
    args = ["simulate", str(SCENARIO), *SHORT, "--json", "--out", str(out)]
    assert main(args) in (status.PASSED, status.FAILED)
    first = (out / "report.json").read_text()
    capsys.readouterr()
    assert main(args) == status.BAD_INPUT
    assert f"{out} holds a run already (report.json)" in capsys.readouterr().err
    assert (out / "report.json").read_text() == first


def test_python_can_flags_get_a_hint_towards_bus(capsys):
    assert main(["up", str(SCENARIO), "-i", "socketcan", "-c", "vcan0"]) == status.BAD_INPUT
    assert "--bus INTERFACE:CHANNEL" in capsys.readouterr().err


def test_a_misspelt_bus_option_is_refused_naming_the_argument_meant_and_leaves_no_run_folder(tmp_path, capsys,
                                                                                               monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = main(["up", str(SCENARIO), "--bus", "virtual:typo-opt", "--bus-opt", "receive_own_mesages=true", *SHORT])
    assert code == status.BAD_INPUT
    err = capsys.readouterr().err
    assert "bus option 'receive_own_mesages'" in err and "did you mean 'receive_own_messages'" in err
    assert not (tmp_path / "runs").exists()


def test_an_inertia_no_drive_could_spin_up_is_refused_naming_the_key_and_the_time(tmp_path, capsys):
    for override, key in (("machine.J=1e9", "machine.J"), ("machine.deviation.J=1e5", "machine.deviation.J")):
        assert main(["simulate", str(SCENARIO), *SHORT, "--set", override, "--out", str(tmp_path / "run")]) == \
            status.BAD_INPUT
        err = capsys.readouterr().err
        assert key in err and "s at full torque" in err and "check the unit (kg·m²)" in err, err
    assert not (tmp_path / "run").exists()
