"""`simulate --compare`: the two shipped controllers by default or any list; its exit says whether the runs
ran (a preset failing or tripping by design is a result, not an error); figures one colour per controller with
the legend beside the data."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest

from hil.commands import status
from hil.commands.main import main
from hil.telemetry import signals as sig
from hil.telemetry.figures import _plot_panel
from hil.telemetry.recording import read_rrd

ROOT = Path(__file__).resolve().parents[3]
SCENARIO = str(ROOT / "scenarios" / "speed-step.toml")
SHORT = ["--rerun", "off", "--no-progress", "--json", "--set", "run.duration=0.3"]


def compare(tmp_path, capsys, *extra: str) -> tuple[int, dict]:
    code = main(["simulate", SCENARIO, *SHORT, "--out", str(tmp_path / "run"), *extra])
    return code, json.loads(capsys.readouterr().out)


def test_a_bare_compare_runs_the_two_shipped_controllers(tmp_path, capsys):
    code, summary = compare(tmp_path, capsys, "--compare")
    assert code == status.PASSED
    assert [r["controller"] for r in summary["runs"]] == ["backstepping", "cascade-pi"]


def test_each_compared_controller_has_its_own_report_in_the_recording(tmp_path, capsys):
    code = main(["simulate", SCENARIO, *SHORT[2:], "--out", str(tmp_path / "run"), "--compare",
                 "--rerun", f"save={tmp_path / 'cmp.rrd'}"])
    summary = json.loads(capsys.readouterr().out)
    rec = read_rrd(tmp_path / "cmp.rrd")
    assert code == status.PASSED
    for run in summary["runs"]:
        name = run["controller"]
        assert rec.documents[f"/{name}/report/summary"].startswith(f"# {name} on {SCENARIO}: **{run['verdict']}**")
        assert rec.static[f"/{name}/report/metrics/rmse_speed_vs_ref_true"] == pytest.approx(run["rmse_speed_vs_ref_true"])


def test_a_listed_compare_runs_those_and_a_trip_is_a_result_not_an_error(tmp_path, capsys):
    # J × 0.05: the speed loop's gains are 20× too high for this machine and every controller trips
    code, summary = compare(tmp_path, capsys, "--compare", "cascade-pi,backstepping-paper,backstepping",
                            "--set", "machine.deviation.J=0.05")
    assert [r["controller"] for r in summary["runs"]] == ["cascade-pi", "backstepping-paper", "backstepping"]
    assert any(r["faults"] for r in summary["runs"]) and not summary["passed"]
    assert code == status.PASSED


@pytest.mark.parametrize(("value", "words"), [("backstepping,nosuch", "unknown controller 'nosuch'"),
                                              ("backstepping", "needs two controllers")])
def test_a_bad_compare_list_is_bad_input_naming_the_option(tmp_path, capsys, value, words):
    code = main(["simulate", SCENARIO, *SHORT, "--out", str(tmp_path / "run"), "--compare", value])
    err = capsys.readouterr().err
    assert code == status.BAD_INPUT and "--compare" in err and words in err
    assert not (tmp_path / "run").exists() or not any((tmp_path / "run").iterdir())


def test_figures_colour_each_run_and_keep_the_legend_off_the_data():
    t_s = np.linspace(0.0, 1.0, 50)
    panel = next(p for p in sig.PANELS if p.key == "speed")
    runs = {f"controller-{j}": {name: (t_s, np.sin(t_s + i + j)) for i, name in enumerate(panel.names)} for j in range(5)}
    fig, ax = plt.subplots()
    try:
        assert _plot_panel(ax, panel, runs)
        colours = {line.get_color() for line in ax.get_lines()}
        assert len(colours) == 5  # one per run, however many signals it has
        legend = ax.get_legend()
        assert [t.get_text() for t in legend.get_texts()] == [*runs, *panel.names]  # 9 entries, not 5 × 4
        fig.canvas.draw()
        assert legend.get_window_extent().x0 >= ax.get_window_extent().x1  # beside the axes, not over the data
        assert "[" in ax.get_ylabel() and "[s]" in ax.get_xlabel()
    finally:
        plt.close(fig)
