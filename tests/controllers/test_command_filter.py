"""Enhanced command filter: barrier |e| < w for any Ts and any jump of α; agreement with continuous time."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import solve_ivp

from controllers.command_filter import CommandFilter, CommandFilterPars, backward_euler_error, filter_rate


def residual_brackets(e, c, w, xi, dt):
    """G(e) − c changes sign within one ulp of e (G(e) = e − dt F(e))."""
    def g(x):
        return x - dt * filter_rate(x, w, xi)

    lo = math.nextafter(abs(e), 0.0)
    hi = min(math.nextafter(abs(e), math.inf), math.nextafter(w, 0.0))
    tol = 1e-9 * abs(c) + 1e-300
    return g(lo) <= abs(c) + tol and (g(hi) >= abs(c) - tol or hi >= math.nextafter(w, 0.0))


def test_filter_rate_is_odd_and_zero_at_zero():
    assert filter_rate(0.0, 1.0, 5.0) == 0.0
    assert filter_rate(0.5, 1.0, 5.0) == -filter_rate(-0.5, 1.0, 5.0)
    assert math.isclose(filter_rate(0.5, 1.0, 5.0), -5.0 * 0.5 - 0.5 / (2.0 * 0.75))


@pytest.mark.parametrize("c", [1e-12, 0.3, 1.0, 10.0, 1e6, 1e15, 1e300])
@pytest.mark.parametrize("dt", [1e-4, 1e-3, 1e-2])
def test_backward_euler_root_is_inside_barrier_and_solves_the_equation(c, dt):
    w, xi = 1.0, 5.0
    for sign in (1.0, -1.0):
        e = backward_euler_error(sign * c, w, xi, dt)
        assert abs(e) < w and math.copysign(1.0, e) == sign
        assert math.isfinite(filter_rate(e, w, xi))
        assert residual_brackets(e, c, w, xi, dt)


jumpy_alpha = st.lists(
    st.one_of(st.floats(min_value=-1e3, max_value=1e3), st.floats(min_value=-1e9, max_value=1e9)),
    min_size=1, max_size=60)


@settings(max_examples=300, deadline=None)
@given(alphas=jumpy_alpha,
       dt=st.floats(min_value=1e-5, max_value=1e-2),
       w=st.floats(min_value=1e-3, max_value=1e3),
       xi=st.floats(min_value=0.0, max_value=1e4))
def test_discrete_filter_never_leaves_the_barrier(alphas, dt, w, xi):
    filt = CommandFilter(CommandFilterPars(w=w, xi=xi))
    filt.reset(alphas[0])
    for alpha in alphas:
        previous = filt.alpha_hat
        alpha_hat, alpha_hat_dot = filt.step(alpha, dt)
        assert abs(filt.e) < w
        assert math.isfinite(alpha_hat) and math.isfinite(alpha_hat_dot)
        assert alpha_hat_dot == filter_rate(filt.e, w, xi)
        assert residual_brackets(filt.e, previous - alpha, w, xi, dt)


def test_forward_euler_would_leave_the_barrier_where_backward_euler_does_not():
    """control-law.md §5: at Ts = 10 ms a step reference drives forward Euler past w; the solve stays inside."""
    w, xi, dt = 0.1, 1.0, 0.01
    e_forward = 0.0
    alpha_hat_forward = 0.0
    filt = CommandFilter(CommandFilterPars(w=w, xi=xi))
    left = False
    for k in range(50):
        alpha = 0.095 if k >= 1 else 0.0
        e_forward = alpha_hat_forward - alpha
        if abs(e_forward) >= w:
            left = True
            break
        alpha_hat_forward += dt * filter_rate(e_forward, w, xi)
        filt.step(alpha, dt)
        assert abs(filt.e) < w
    assert left


def test_discrete_filter_matches_continuous_time_at_1ms():
    w, xi, dt = 0.1, 1.0, 1e-3
    def alpha(t):
        return math.sin(t) + 0.5 * math.sin(3.0 * t)

    sol = solve_ivp(lambda t, y: [filter_rate(y[0] - alpha(t), w, xi)], (0.0, 10.0), [alpha(0.0)],
                    method="LSODA", rtol=1e-10, atol=1e-12, dense_output=True)
    filt = CommandFilter(CommandFilterPars(w=w, xi=xi))
    filt.reset(alpha(0.0))
    worst = 0.0
    for k in range(1, 10001):
        t = k * dt
        alpha_hat, _ = filt.step(alpha(t), dt)
        worst = max(worst, abs(alpha_hat - sol.sol(t)[0]))
    assert worst < 3e-3
    assert np.isfinite(worst)
