"""The speed/angle estimator: pole placement, exact tracking of the model, the angle wrap, the resolution estimate."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from controllers.gains import GainError
from controllers.speed_estimator import SpeedEstimator, SpeedEstimatorPars, estimator_gains

N_P = 3
TS = 1e-3
G_1 = 1.5 * 3 * 0.545 / 0.015


def prediction_error_matrix(gains, dt=TS):
    """A (I − l C) of the prediction error (module docstring), in physical units."""
    l_theta, l_omega, l_d = gains
    a = np.array([[1.0, N_P * dt, 0.5 * N_P * dt * dt], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    l = np.array([[l_theta], [l_omega], [l_d]])
    return a @ (np.eye(3) - l @ np.array([[1.0, 0.0, 0.0]]))


@settings(max_examples=50, deadline=None)
@given(p=st.tuples(*[st.floats(min_value=5.0, max_value=900.0)] * 3), dt=st.floats(min_value=1e-4, max_value=1e-3))
def test_gains_place_the_three_poles(p, dt):
    eigenvalues = np.sort(np.linalg.eigvals(prediction_error_matrix(estimator_gains(p, N_P, dt), dt)).real)
    np.testing.assert_allclose(eigenvalues, np.sort(np.exp(-np.array(p) * dt)), atol=2e-4)


def run(estimator, theta0, omega0, accel_known, accel_unknown, ticks, counts=0):
    """Drive the estimator with an exactly integrated shaft; returns (errors of ωhat, of dhat)."""
    theta, omega = theta0, omega0
    q = 2.0 * math.pi * N_P / counts if counts else 0.0
    i_q = accel_known / G_1
    err_w, err_d = [], []
    for _ in range(ticks):
        measured = q * math.floor(theta / q) if q else theta
        estimator.update(math.remainder(measured, 2.0 * math.pi), omega, i_q, G_1, TS)
        err_w.append(estimator.omega_m - omega)
        err_d.append(estimator.d_hat - accel_unknown)
        accel = accel_known + accel_unknown
        theta += N_P * TS * (omega + 0.5 * TS * accel)
        omega += TS * accel
    return np.array(err_w), np.array(err_d)


def test_constant_unknown_acceleration_is_estimated_without_error():
    est = SpeedEstimator(SpeedEstimatorPars(bandwidth=150.0), N_P, 0.0)
    err_w, err_d = run(est, 0.3, 100.0, accel_known=500.0, accel_unknown=-933.0, ticks=600)
    assert abs(err_w[-1]) < 1e-6 and abs(err_d[-1]) < 1e-4
    assert np.max(np.abs(err_w)) < 8.0


def test_the_known_torque_is_fed_forward_not_estimated():
    est = SpeedEstimator(SpeedEstimatorPars(bandwidth=100.0), N_P, 0.0)
    err_w, err_d = run(est, 0.0, 20.0, accel_known=800.0, accel_unknown=0.0, ticks=300)
    assert np.max(np.abs(err_w)) < 1e-9 and np.max(np.abs(err_d)) < 1e-6


def test_the_angle_wraps_without_a_jump():
    est = SpeedEstimator(SpeedEstimatorPars(), N_P, 0.0)
    err_w, _ = run(est, math.pi - 0.01, 150.0, accel_known=0.0, accel_unknown=0.0, ticks=2000)
    assert np.max(np.abs(err_w)) < 1e-9


@pytest.mark.parametrize("counts, low, high", [(0, 0.0, 0.1), (8192, 0.6, 1.6), (2048, 3.0, 6.0)])
def test_resolution_estimate_scales_with_the_encoder(counts, low, high):
    est = SpeedEstimator(SpeedEstimatorPars(bandwidth=150.0), N_P, 0.0)
    run(est, 0.1, 100.0, accel_known=0.0, accel_unknown=0.0, ticks=1500, counts=counts)
    assert low <= est.speed_resolution <= high


def test_quantisation_noise_on_the_speed_estimate_is_small():
    """2048 counts: the raw backward difference moves in 3.07 rad/s steps, the estimate by hundredths."""
    est = SpeedEstimator(SpeedEstimatorPars(bandwidth=150.0), N_P, 0.0)
    err_w, _ = run(est, 0.1, 100.0, accel_known=0.0, accel_unknown=0.0, ticks=1500, counts=2048)
    assert np.sqrt(np.mean(np.diff(err_w[500:]) ** 2)) < 0.07


def test_reset_restarts_from_the_measured_angle_and_speed():
    est = SpeedEstimator(SpeedEstimatorPars(), N_P, 0.0)
    est.update(1.0, 7.0, 2.0, G_1, TS)
    est.reset()
    theta, omega = est.update(-2.5, 42.0, 0.0, G_1, TS)
    assert (theta, omega, est.d_hat) == (-2.5, 42.0, 0.0)


@pytest.mark.parametrize("pars", [{"bandwidth": 0.0}, {"bandwidth": math.inf}, {"disturbance_ratio": -1.0}])
def test_bad_parameters_name_the_field(pars):
    with pytest.raises(GainError) as info:
        SpeedEstimatorPars(**pars)
    assert info.value.field in pars
