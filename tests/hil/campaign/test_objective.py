"""The [tune] objective: keys checked with the key named, J from the truth metrics, losing cells penalised."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pytest

from hil.campaign.objective import health_bounds, losing_reasons, parse_tune, score_rows
from hil.config.scenario import parse_scenario
from hil.config.table import Table
from hil.errors import ConfigError

SPEED_STEP = Path(__file__).resolve().parents[3] / "scenarios" / "speed-step.toml"


def spec(**tune):
    return parse_tune(Table({"objective": {"rmse_speed_vs_ref_true": 1.0,
                                           "load_peak_dev_true": {"weight": 0.5, "aggregate": "max"}}, **tune}, "tune"))


@pytest.mark.parametrize("tune, key, problem", [
    ({"objective": {"rmse_speed_vs_ref_tru": 1.0}}, "tune.objective.rmse_speed_vs_ref_tru", "did you mean 'rmse_speed_vs_ref_true'"),
    ({"objective": {"load_recovery_time_true": 1.0}}, "tune.objective.load_recovery_time_true", "use load_residual_true"),
    ({"objective": {"u_q_ac_rms": -1.0}}, "tune.objective.u_q_ac_rms", "weight > 0"),
    ({"objective": {"u_q_ac_rms": {"weight": 1.0, "aggregate": "p90"}}}, "tune.objective.u_q_ac_rms.aggregate", "one of"),
    ({"objective": {}}, "tune.objective", "non-empty"),
    ({"objective": {"u_q_ac_rms": 1.0}, "health": {"max_peak_i_over_trip": 0.9}}, "tune.health.max_peak_i_over_trip",
     "did you mean 'max_peak_i_over_trip_true'"),
    ({"objective": {"u_q_ac_rms": 1.0}, "penalti": 5.0}, "tune.penalti", "unknown key"),
])
def test_a_bad_key_is_named(tune, key, problem):
    with pytest.raises(ConfigError) as exc:
        parse_tune(Table(tune, "tune"))
    assert exc.value.key == key and problem in str(exc.value)


def row(cell, **metrics):
    return {"cell": cell, "status": "ok", "tripped": False, "error": None, **metrics}


BOUNDS = [{"max_peak_i_over_trip_true": 0.8, "max_u_q_limit_cycle_amplitude": 6.2}] * 3


def test_j_is_the_weighted_aggregates_over_the_cells_that_define_each_metric():
    rows = [row(0, rmse_speed_vs_ref_true=1.0, load_peak_dev_true=None),
            row(1, rmse_speed_vs_ref_true=2.0, load_peak_dev_true=10.0),
            row(2, rmse_speed_vs_ref_true=4.0, load_peak_dev_true=12.0)]
    score = score_rows(rows, BOUNDS, spec())
    assert score.aggregates == {"rmse_speed_vs_ref_true": pytest.approx(7.0 / 3.0), "load_peak_dev_true": 12.0}
    assert score.value == pytest.approx(7.0 / 3.0 + 0.5 * 12.0) and not score.losing


def test_a_trip_or_a_broken_health_bound_loses_whatever_the_metrics():
    rows = [row(0, rmse_speed_vs_ref_true=0.1, peak_i_over_trip_true=0.85),
            {**row(1, rmse_speed_vs_ref_true=0.1), "status": "tripped", "tripped": True, "error": "over-current"},
            row(2, rmse_speed_vs_ref_true=0.1, peak_i_over_trip_true=0.5, load_peak_dev_true=1.0)]
    score = score_rows(rows, BOUNDS, spec(penalty=100.0))
    # violations: 0.05 / 0.8 above the peak-current bound, 1 for the trip
    assert score.value == pytest.approx(100.0 * (1.0 + (0.0625 + 1.0) / 3.0))
    assert score.losing == {0: ("peak_i_over_trip_true = 0.85 > 0.8",), 1: ("tripped: over-current",)}
    poor_but_healthy = score_rows([row(i, rmse_speed_vs_ref_true=50.0, load_peak_dev_true=50.0) for i in range(3)],
                                  BOUNDS, spec(penalty=100.0))
    assert poor_but_healthy.value == pytest.approx(75.0) and poor_but_healthy.value < score.value


def test_a_losing_trial_nearer_its_bounds_scores_better_and_still_loses_to_any_winner():
    near = score_rows([row(0, peak_i_over_trip_true=0.81), row(1), row(2)], BOUNDS, spec(penalty=100.0))
    far = score_rows([row(0, peak_i_over_trip_true=0.95), row(1), row(2)], BOUNDS, spec(penalty=100.0))
    two_far = score_rows([row(0, peak_i_over_trip_true=2.0), row(1, u_q_limit_cycle_amplitude=20.0), row(2)],
                         BOUNDS, spec(penalty=100.0))
    assert near.value == pytest.approx(100.0 * (1.0 + 0.0125 / 3.0))
    assert 100.0 < near.value < far.value < two_far.value == pytest.approx(100.0 * (1.0 + 2.0 / 3.0))


def test_health_overrides_replace_a_bound_and_an_undefined_metric_is_not_a_failure():
    assert losing_reasons(row(0, peak_i_over_trip_true=0.85, u_q_limit_cycle_amplitude=None),
                          {"max_peak_i_over_trip_true": 0.9, "max_u_q_limit_cycle_amplitude": 6.2}) == []


def test_a_metric_defined_in_no_cell_is_an_error_naming_it():
    with pytest.raises(ConfigError) as exc:
        score_rows([row(0, rmse_speed_vs_ref_true=1.0, load_peak_dev_true=None)], BOUNDS, spec())
    assert exc.value.key == "tune.objective.load_peak_dev_true"
    assert math.isfinite(score_rows([row(0, rmse_speed_vs_ref_true=1.0, load_peak_dev_true=3.0)], BOUNDS, spec()).value)


def test_health_takes_any_criterion_key_and_a_min_key_bounds_from_below():
    tune = spec(health={"max_saturated_fraction": 0.01, "min_steady_window_s": 0.2})
    assert dict(tune.health) == {"max_saturated_fraction": 0.01, "min_steady_window_s": 0.2} and not tune.cell_criteria
    bounds = {**BOUNDS[0], **tune.health}
    assert losing_reasons(row(0, saturated_fraction=0.02, steady_window_s=0.1), bounds) == [
        "saturated_fraction = 0.02 > 0.01", "steady_window_s = 0.1 < 0.2"]
    assert losing_reasons(row(0, saturated_fraction=0.01, steady_window_s=0.2), bounds) == []


def _cell(criteria):
    data = tomllib.loads(SPEED_STEP.read_text())
    data["criteria"] = criteria
    return parse_scenario(data, str(SPEED_STEP))


def test_cell_criteria_hold_each_cell_to_its_own_criteria_after_health():
    """A group's criteria are about its own cells: with cell_criteria = true they are bounds too, and replace
    [tune] health for the same key; without, only the drive-health keys of a cell's [criteria] count."""
    cell = _cell({"max_saturated_fraction": 0.01, "max_peak_i_over_trip_true": 0.7, "max_e1_over_w1": 1.0})
    on = health_bounds(cell, spec(health={"max_peak_i_over_trip_true": 0.74, "max_torque_ripple_std": 0.5},
                                  cell_criteria=True))
    assert (on["max_saturated_fraction"], on["max_peak_i_over_trip_true"], on["max_torque_ripple_std"]) == (0.01, 0.7, 0.5)
    assert on["max_e1_over_w1"] == 1.0 and on["max_u_q_limit_cycle_amplitude"] == pytest.approx(6.2354, abs=1e-4)
    off = health_bounds(cell, spec(health={"max_peak_i_over_trip_true": 0.74}))
    assert "max_saturated_fraction" not in off and "max_e1_over_w1" not in off
    assert off["max_peak_i_over_trip_true"] == 0.74
