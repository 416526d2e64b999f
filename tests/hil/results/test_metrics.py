"""Metrics of known synthetic traces."""

import math

import numpy as np
import pytest

from hil.results.metrics import Traces, compute_metrics, settling_and_overshoot
from controllers.reference import RampSetpoint, SineSetpoint, StepSetpoint, TableSetpoint
from hil.results.verdict import evaluate


def _traces(t, ref, omega, e1=None, u=None, sat=None):
    n = t.size
    return Traces(t, ref, omega, np.zeros(n) if e1 is None else e1,
                  np.zeros(n) if u is None else u, np.zeros(n) if sat is None else sat)


def test_first_order_response_settles_at_its_analytic_time():
    t = np.arange(0, 2.0, 1e-3)
    tau = 0.05
    omega = np.where(t >= 0.1, 100.0 * (1 - np.exp(-(t - 0.1) / tau)), 0.0)
    settling, overshoot = settling_and_overshoot(_traces(t, omega, omega), [(0.1, 0.0, 100.0)], [1.0])
    # |ω − 100| ≤ 2 rad/s  ⇔  t − 0.1 ≥ τ ln 50
    assert settling == pytest.approx(tau * math.log(50), abs=1.5e-3)
    assert overshoot == 0.0


def test_overshoot_is_percent_of_step_and_window_ends_at_load_step():
    t = np.arange(0, 2.0, 1e-3)
    omega = np.where(t >= 0.1, 100.0, 0.0)
    omega[(t > 0.2) & (t < 0.3)] = 105.0
    omega[t > 1.0] = 150.0  # after the load step: must not count
    settling, overshoot = settling_and_overshoot(_traces(t, omega, omega), [(0.1, 0.0, 100.0)], [1.0])
    assert overshoot == pytest.approx(5.0)
    assert settling == pytest.approx(0.2, abs=2e-3)


def test_never_settling_reports_none():
    t = np.arange(0, 1.0, 1e-3)
    omega = np.full(t.size, 50.0)
    settling, _ = settling_and_overshoot(_traces(t, omega, omega), [(0.1, 0.0, 100.0)], [])
    assert settling is None


def test_error_metrics():
    t = np.arange(0, 1.0, 1e-3)
    ref = np.full(t.size, 10.0)
    omega = ref + np.where(t > 0.9, 0.3, 1.0)
    u = np.linspace(0, 200, t.size)
    sat = (t > 0.75).astype(float)
    e1 = np.full(t.size, 0.4)
    m = compute_metrics(_traces(t, ref, omega, e1, u, sat))
    assert m["final_abs_speed_error"] == pytest.approx(1.0)  # last 0.2 s includes t in (0.8, 0.9]
    n_late = int(np.count_nonzero(t > 0.9))
    assert m["mean_abs_speed_error"] == pytest.approx(((t.size - n_late) * 1.0 + n_late * 0.3) / t.size)
    assert m["peak_abs_u"] == pytest.approx(200.0)
    assert m["saturated_fraction"] == pytest.approx(0.25, abs=2e-3)
    assert m["max_e1_over_w1"] == pytest.approx(0.4)


def test_verdict_bounds_and_missing_metric():
    assert evaluate({"max_rmse_speed": 1.0}, {"rmse_speed": 0.5}) == []
    assert "rmse_speed" in evaluate({"max_rmse_speed": 1.0}, {"rmse_speed": 1.5})[0]
    assert "unavailable" in evaluate({"max_settling_time": 1.0}, {"settling_time": None})[0]
    filter_bound = {"max_e1_over_w1": 1.0}
    assert evaluate(filter_bound, {"controller": "cascade-pi", "max_e1_over_w1": None}) == []
    assert evaluate(filter_bound, {"controller": "backstepping", "max_e1_over_w1": None}) != []


def test_setpoint_profiles():
    assert StepSetpoint(0.1, 0.0, 100.0).value(0.0999) == 0.0
    assert StepSetpoint(0.1, 0.0, 100.0).value(0.1) == 100.0
    assert RampSetpoint(0.0, 1.0, 0.0, 10.0).value(0.25) == pytest.approx(2.5)
    assert SineSetpoint(5.0, 2.0, 1.0).value(0.25) == pytest.approx(7.0)
    table = TableSetpoint((0.0, 1.0, 2.0), (0.0, 50.0, -20.0))
    assert [table.value(x) for x in (0.5, 1.0, 1.5, 3.0)] == [0.0, 50.0, 50.0, -20.0]
    assert table.events() == ((1.0, 0.0, 50.0), (2.0, 50.0, -20.0))
