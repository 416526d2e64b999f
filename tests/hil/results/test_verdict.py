"""The verdict of a run: criteria on every metric, the drive-health defaults, the timing default of real-time runs."""

import math

import pytest

from hil.results.catalog import METRICS
from hil.results.verdict import (CRITERIA, DRIVE_HEALTH, REALTIME_DEFAULTS, drive_health_criteria,
                                 effective_criteria, evaluate, verdict)
from plant_emulator.params import default_pmsm


def test_realtime_runs_are_judged_on_deadline_misses_unless_the_scenario_says_otherwise():
    assert effective_criteria({}, "lockstep") == {}
    assert effective_criteria({}, "realtime") == REALTIME_DEFAULTS == {"max_deadline_miss_fraction": 0.01}
    assert effective_criteria({"max_deadline_miss_fraction": 0.2}, "realtime") == {"max_deadline_miss_fraction": 0.2}
    failures = evaluate(effective_criteria({}, "realtime"), {"controller": "backstepping", "deadline_miss_fraction": 0.176})
    assert failures == ["deadline_miss_fraction = 0.176 > 0.01 (max_deadline_miss_fraction)"]


def test_every_metric_has_a_criterion_in_its_direction():
    for spec in METRICS.values():
        keys = [k for k, metric in CRITERIA.items() if metric == spec.name]
        expected = {"lower": 1, "higher": 1, "band": 2}[spec.direction]
        assert len(keys) == expected, spec
    assert CRITERIA["max_u_q_limit_cycle_amplitude"] == "u_q_limit_cycle_amplitude"
    assert CRITERIA["min_steady_window_s"] == "steady_window_s"
    assert {"min_u_q_limit_cycle_hz", "max_u_q_limit_cycle_hz"} <= set(CRITERIA)


def test_min_bounds_from_below_and_max_from_above():
    metrics = {"controller": "cascade-pi", "steady_window_s": 0.1, "u_q_limit_cycle_hz": 102.0}
    assert evaluate({"min_steady_window_s": 0.3}, metrics) == ["steady_window_s = 0.1 < 0.3 (min_steady_window_s)"]
    assert evaluate({"min_u_q_limit_cycle_hz": 50.0, "max_u_q_limit_cycle_hz": 200.0}, metrics) == []
    assert evaluate({"max_u_q_limit_cycle_hz": 100.0}, metrics) == ["u_q_limit_cycle_hz = 102 > 100 (max_u_q_limit_cycle_hz)"]


def test_drive_health_bounds_of_the_default_machine():
    pars = default_pmsm()
    bounds = drive_health_criteria(pars)
    assert set(bounds) == set(DRIVE_HEALTH)
    assert bounds["max_u_q_limit_cycle_amplitude"] == pytest.approx(0.02 * 540.0 / math.sqrt(3.0))  # 6.24 V
    assert bounds["max_torque_limit_cycle_amplitude"] == pytest.approx(0.7)
    assert bounds["max_peak_i_over_trip_true"] == 0.8
    assert bounds["max_final_abs_speed_error_vs_sp_true"] == pytest.approx(0.01 * pars.omega_m_max)


def test_a_default_names_itself_and_is_not_applied_to_an_undefined_metric_but_a_scenario_bound_is():
    defaults = drive_health_criteria(default_pmsm())
    metrics = {"controller": "backstepping", "u_q_limit_cycle_amplitude": 40.5, "torque_limit_cycle_amplitude": None,
               "peak_i_over_trip_true": 0.5, "final_abs_speed_error_vs_sp_true": 0.1}
    assert evaluate({}, metrics, defaults) == [
        "u_q_limit_cycle_amplitude = 40.5 > 6.23538 (max_u_q_limit_cycle_amplitude, drive-health default: 2 % of u_dc/√3)"]
    # the scenario's own key replaces the default and fails an undefined metric
    assert evaluate({"max_u_q_limit_cycle_amplitude": 50.0, "max_torque_limit_cycle_amplitude": 1.0}, metrics, defaults) == [
        "torque_limit_cycle_amplitude unavailable (criterion max_torque_limit_cycle_amplitude = 1.0)"]


def test_verdict_order():
    assert verdict([], [], False) == "PASS"
    assert verdict(["x"], [], False) == "FAIL"
    assert verdict(["x"], ["plant trip"], False) == "FAULT"
    # issue #20: a fault is never hidden, not even by a signal that ended the run afterwards
    assert verdict(["x"], ["plant trip"], True) == "FAULT"
    assert verdict(["x"], [], True) == "INTERRUPTED"
    assert verdict(["x"], [], False, ["ran 2589 of 4000 planned ticks"]) == "INCOMPLETE"
    assert verdict([], [], False, ["ran 2589 of 4000 planned ticks"]) == "INCOMPLETE"
    assert verdict([], ["plant trip"], False, ["ran 2589 of 4000 planned ticks"]) == "FAULT"


def test_judge_lists_the_bounds_it_applied_and_leaves_out_defaults_on_undefined_metrics():
    from hil.config.scenario import load_scenario
    from hil.results.verdict import judge

    scenario = load_scenario("speed-step", {"criteria": {"max_rmse_speed": 2.0}})
    metrics = {"controller": "backstepping", "rmse_speed": 1.0, "u_q_limit_cycle_amplitude": None,
               "torque_limit_cycle_amplitude": None, "peak_i_over_trip_true": 0.9,
               "final_abs_speed_error_vs_sp_true": 0.1, "faults": []}
    criteria, failures = judge(scenario, metrics)
    assert set(criteria) == {"max_rmse_speed", "max_peak_i_over_trip_true", "max_final_abs_speed_error_vs_sp_true"}
    assert failures == ["peak_i_over_trip_true = 0.9 > 0.8 (max_peak_i_over_trip_true, drive-health default: "
                        "80 % of the trip level)"]
    off = load_scenario("speed-step", {"criteria": {"drive_health": False}})
    assert judge(off, metrics) == ({}, [])
    tripped = judge(scenario, {**metrics, "faults": ["over-current trip"]})
    assert tripped == ({"max_rmse_speed": 2.0}, [])   # a trip is the FAULT verdict, not a list of default failures
