"""campaigns/scoreboard.py: goals from a file, declared directions, ties by tolerance, undefined apart, bootstrap intervals."""

from __future__ import annotations

import importlib.util
import math
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
_spec = importlib.util.spec_from_file_location("scoreboard", ROOT / "campaigns" / "scoreboard.py")
scoreboard = sys.modules.setdefault("scoreboard", importlib.util.module_from_spec(_spec))
_spec.loader.exec_module(scoreboard)

GOALS = scoreboard.load_goals(scoreboard.DEFAULT_GOALS)


def row(controller: str, tripped=False, ac=0.0, ripple=0.0, peak=1.0, residual=0.0, rmse=1.0, **axes) -> dict:
    return {"cell": 0, "cell_id": "x", "group": "grid", "run.controller": controller, "status": "ok", **axes,
            "tripped": tripped, "u_q_ac_rms": ac, "torque_ripple_std": ripple, "load_peak_dev_true": peak,
            "load_residual_true": residual, "rmse_speed_vs_ref_true": rmse}


def test_the_shipped_goals_declare_metric_and_direction():
    for goal in GOALS.goals:
        if goal.kind != "all":
            assert goal.metric and goal.direction in scoreboard.DIRECTIONS
    assert GOALS.relative == 0.01


def test_pairs_by_every_other_axis():
    rows = [row("backstepping", peak=0.5, encoder="ideal", J=0.8), row("backstepping", peak=2.0, encoder="2048", J=0.8),
            row("cascade-pi", encoder="2048", J=0.8), row("cascade-pi", encoder="ideal", J=0.8),
            row("cascade-pi", encoder="ideal", J=1.2)]
    pairs = scoreboard.pair_cells(rows, "backstepping", "cascade-pi")
    assert [(c["encoder"], b["encoder"]) for c, b in pairs] == [("ideal", "ideal"), ("2048", "2048")]
    result = scoreboard.score(pairs, GOALS)
    assert result.of("load_peak").rate == 0.5 and result.of("no_new_trip").rate == 1.0
    assert result.of("load_peak").counts["win"] == 1 and result.of("load_peak").counts["loss"] == 1


@pytest.mark.parametrize("candidate, baseline, expected", [
    ({"tripped": True}, {}, {"no_new_trip": "failed"}),
    ({"tripped": True}, {"tripped": True}, {}),
    ({"ac": 0.3}, {"ac": 0.1}, {}),                       # 2 × 0.1 + 0.1 V
    ({"ac": 0.31}, {"ac": 0.1}, {"voltage_ripple": "failed"}),
    ({"ac": 2.0}, {"ac": 0.25}, {"voltage_ripple": "failed"}),   # the old 2-V floor passed 8 × the PI's
    ({"ripple": 0.25}, {"ripple": 0.1}, {}),
    ({"ripple": 0.26}, {"ripple": 0.1}, {"torque_ripple": "failed"}),
    ({"peak": 1.05}, {}, {"load_peak": "loss", "load_and_rmse": "failed"}),
    ({"rmse": 1.05}, {}, {"rmse": "loss", "load_and_rmse": "failed"}),
    ({"residual": 6.0}, {"residual": 0.001}, {"load_residual": "loss", "load_and_rmse": "failed"}),
    ({"peak": None}, {"peak": None}, {"load_peak": "undefined", "load_and_rmse": "undefined"}),
    ({"peak": None}, {}, {"load_peak": "undefined", "load_and_rmse": "undefined"}),
])
def test_each_goal(candidate, baseline, expected):
    checks = scoreboard.check_pair(row("backstepping", **candidate), row("cascade-pi", **baseline), GOALS)
    assert {name: o for name, o in checks.items() if o not in scoreboard.HELD} == expected


def test_ties_are_within_the_stated_tolerance_and_reported_as_ties():
    base = row("cascade-pi", peak=1.0)
    assert scoreboard.check_pair(row("backstepping", peak=1.0 + 0.01 + 0.001), base, GOALS)["load_peak"] == "tie"
    assert scoreboard.check_pair(row("backstepping", peak=1.02), base, GOALS)["load_peak"] == "loss"
    assert scoreboard.check_pair(row("backstepping", peak=0.98), base, GOALS)["load_peak"] == "win"


def test_undefined_pairs_are_counted_apart_and_a_goal_defined_nowhere_does_not_decide():
    pairs = [(row("backstepping", peak=None), row("cascade-pi", peak=None))] * 3
    result = scoreboard.score(pairs, GOALS)
    peak = result.of("load_peak")
    assert peak.counts["undefined"] == 3 and peak.defined == 0 and peak.holds is None and math.isnan(peak.rate)
    assert result.of("rmse").holds is True and result.all_hold


def test_a_higher_is_better_goal_and_a_bound_in_that_direction(tmp_path):
    goals_file = tmp_path / "g.toml"
    goals_file.write_text('[[goal]]\nname = "window"\nkind = "win"\nmetric = "steady_window_s"\ndirection = "higher"\n'
                          'required = 1.0\n')
    goals = scoreboard.load_goals(goals_file)
    better = scoreboard.check_pair({"steady_window_s": 0.5}, {"steady_window_s": 0.3}, goals)
    worse = scoreboard.check_pair({"steady_window_s": 0.2}, {"steady_window_s": 0.3}, goals)
    assert better == {"window": "win"} and worse == {"window": "loss"}


def test_bootstrap_interval_brackets_the_rate():
    import numpy as np

    held = np.array([1.0] * 80 + [0.0] * 20)
    low, high = scoreboard.bootstrap_interval(held, 2000, 17)
    assert low < 0.8 < high and 0.7 < low and high < 0.9     # binomial: ±1.96·sqrt(0.16/100) = ±0.078
    pairs = [(row("backstepping", rmse=0.5), row("cascade-pi"))] * 8 + [(row("backstepping", rmse=2.0), row("cascade-pi"))] * 2
    rmse = scoreboard.score(pairs, GOALS).of("rmse")
    assert rmse.rate == 0.8 and rmse.low <= 0.8 <= rmse.high and rmse.holds


@pytest.mark.parametrize("text, message", [
    ('[[goal]]\nname = "x"\nkind = "win"\nmetric = "load_dip_true"\ndirection = "lower"\nrequired = 1\n', "not a campaign metric"),
    ('[[goal]]\nname = "x"\nkind = "win"\nmetric = "rmse_speed"\nrequired = 1\n', "direction: must be declared"),
    ('[[goal]]\nname = "x"\nkind = "best"\nrequired = 1\n', "kind: 'best' is not one of"),
    ('[[goal]]\nname = "x"\nkind = "all"\nof = ["y"]\nrequired = 1\n', "must name goals defined above it"),
    ('[[goal]]\nname = "x"\nkind = "no_new_trip"\nmetric = "tripped"\ndirection = "lower"\nrequired = 1\nfactr = 2\n', "factr: unknown key"),
])
def test_a_bad_goals_file_is_refused_with_exit_2(tmp_path, text, message, capsys):
    goals_file = tmp_path / "g.toml"
    goals_file.write_text(text)
    with pytest.raises(scoreboard.GoalsError, match=message):
        scoreboard.load_goals(goals_file)
    results = tmp_path / "r.parquet"
    results.write_bytes(b"")
    assert scoreboard.main([str(results), "--goals", str(goals_file)]) == 2
    assert message.split(":")[0] in capsys.readouterr().err


def test_the_report_prints_rates_intervals_counts_and_undefined(tmp_path, capsys):
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = []
    for i in range(10):
        rows.append(row("backstepping", rmse=0.5 if i < 9 else 2.0, peak=None, cell=i, J=float(i)))
        rows.append(row("cascade-pi", peak=None, cell=i, J=float(i)))
    path = tmp_path / "results.parquet"
    pq.write_table(pa.Table.from_pylist(rows), path)
    assert scoreboard.main([str(path)]) == 0
    out = capsys.readouterr().out
    assert "10 paired cells" in out
    rmse_line = next(line for line in out.splitlines() if line.strip().startswith("rmse "))
    assert " 90.0 % [" in rmse_line and "win 9, tie 0, loss 1, undefined 0" in rmse_line
    assert "load_peak       undefined in every cell (10)" in out


BOUNDS = {"u_q_limit_cycle_amplitude": 6.2, "torque_limit_cycle_amplitude": 0.7}


def contest_rows(law_trips=False) -> list[dict]:
    rows = []
    for j, (law_rmse, pi_rmse) in enumerate([(1.0, 2.0), (1.0, 2.0), (3.0, 1.0), (1.0, 1.001)]):
        for name, rmse in (("backstepping", law_rmse), ("cascade-pi", pi_rmse)):
            rows.append({**row(name, rmse=rmse, J=j, tripped=law_trips and name == "backstepping" and j == 0),
                         "peak_i_over_trip_true": 0.95 if name == "cascade-pi" and j == 3 else 0.5,
                         "u_q_limit_cycle_amplitude": 0.1, "torque_limit_cycle_amplitude": 0.01})
    return rows


def test_the_contest_counts_health_and_each_sides_wins_with_intervals():
    text, clean = scoreboard.contest_report(contest_rows(), GOALS, BOUNDS)
    lines = text.splitlines()
    assert "backstepping: 4 cells: 0 tripped, 0 errors, 0 oscillating, peak current max 0.50 of the trip, 0 cells above 0.9" in lines
    assert "cascade-pi: 4 cells: 0 tripped, 0 errors, 0 oscillating, peak current max 0.95 of the trip, 1 cells above 0.9" in lines
    assert not clean  # a cell above 90 % of the trip
    rmse = next(line for line in lines if line.strip().startswith("rmse_speed_vs_ref_true") and "better" in line)
    assert "backstepping better  50.0 %" in rmse and "tie  25.0 %" in rmse and "cascade-pi better  25.0 %" in rmse
    assert "(4 defined)" in rmse


def test_a_trip_makes_the_contest_unclean_and_is_counted():
    rows = [r for r in contest_rows(law_trips=True) if r["J"] != 3]
    text, clean = scoreboard.contest_report(rows, GOALS, BOUNDS)
    assert "backstepping: 3 cells: 1 tripped" in text and not clean
    text, clean = scoreboard.contest_report([r for r in rows if r["J"] != 0], GOALS, BOUNDS)
    assert clean
