"""A run folder travels: it keeps the scenario's text as the run read it (scenario.toml), so `replay` works on it
from any working directory, after the scenario file changed; a start that fails leaves no folder behind."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from hil.commands import status
from hil.commands.main import main

ROOT = Path(__file__).resolve().parents[3]


def test_replay_works_from_another_folder_after_the_scenario_file_changed(tmp_path, capsys, monkeypatch):
    work = tmp_path / "work"
    (work / "scenarios").mkdir(parents=True)
    shutil.copy(ROOT / "scenarios" / "speed-step.toml", work / "scenarios" / "mine.toml")
    monkeypatch.chdir(work)
    run = tmp_path / "run"
    code = main(["up", "scenarios/mine.toml", "--bus", f"virtual:travel-{tmp_path.name}", "--rerun", "off",
                 "--no-progress", "--json", "--duration", "0.3", "--can-log", "--out", str(run)])
    assert code in (status.PASSED, status.FAILED)
    report = json.loads(capsys.readouterr().out)
    assert report["scenario"] == "scenarios/mine.toml"
    assert (run / "scenario.toml").read_text() == (ROOT / "scenarios" / "speed-step.toml").read_text()
    # the original is edited (a different gain) and the run is replayed from elsewhere
    (work / "scenarios" / "mine.toml").write_text("this is not TOML any more")
    monkeypatch.chdir(tmp_path)
    assert main(["replay", str(run / "bus.blf"), "--json", "--no-figure"]) == status.PASSED
    summary = json.loads(capsys.readouterr().out)
    assert summary["agree"] and summary["bit_exact"] and summary["rows"] == report["ticks"] == 300


def test_a_bus_that_cannot_be_opened_leaves_no_runs_folder(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code = main(["up", str(ROOT / "scenarios" / "speed-step.toml"), "--bus", "socketcan:nosuchcan7", "--rerun", "off",
                 "--no-progress"])
    assert code == status.BAD_INPUT
    assert "nosuchcan7" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()
