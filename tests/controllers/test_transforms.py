"""Clarke/Park transforms (amplitude-invariant) and voltage limiting."""

import math

from hypothesis import given, settings, strategies as st

from controllers.transforms import clarke, inverse_clarke, inverse_park, limit_voltage_d_first, park

finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False)
angle = st.floats(min_value=-100.0, max_value=100.0, allow_nan=False)


def close(a, b, scale=1.0):
    return abs(a - b) <= 1e-9 * (1.0 + scale)


def test_clarke_is_amplitude_invariant():
    amplitude, theta = 6.08, 0.7
    i_a = amplitude * math.cos(theta)
    i_b = amplitude * math.cos(theta - 2.0 * math.pi / 3.0)
    i_alpha, i_beta = clarke(i_a, i_b)
    assert math.isclose(i_alpha, amplitude * math.cos(theta), rel_tol=1e-12)
    assert math.isclose(i_beta, amplitude * math.sin(theta), rel_tol=1e-12)
    assert math.isclose(math.hypot(i_alpha, i_beta), amplitude, rel_tol=1e-12)


def test_park_of_aligned_vector_is_pure_d():
    theta = 1.2
    x_d, x_q = park(math.cos(theta), math.sin(theta), theta)
    assert math.isclose(x_d, 1.0, rel_tol=1e-12) and abs(x_q) < 1e-12
    x_d, x_q = park(-math.sin(theta), math.cos(theta), theta)
    assert abs(x_d) < 1e-12 and math.isclose(x_q, 1.0, rel_tol=1e-12)


@settings(deadline=None)  # the first example may load compiled kernels from the cache
@given(finite, finite)
def test_clarke_round_trip(i_a, i_b):
    a, b, c = inverse_clarke(*clarke(i_a, i_b))
    scale = abs(i_a) + abs(i_b)
    assert close(a, i_a, scale) and close(b, i_b, scale) and close(c, -i_a - i_b, scale)


@settings(deadline=None)  # the first example may load compiled kernels from the cache
@given(finite, finite, angle)
def test_park_round_trip_and_norm(x_alpha, x_beta, theta):
    x_d, x_q = park(x_alpha, x_beta, theta)
    scale = abs(x_alpha) + abs(x_beta)
    assert close(math.hypot(x_d, x_q), math.hypot(x_alpha, x_beta), scale)
    back = inverse_park(x_d, x_q, theta)
    assert close(back[0], x_alpha, scale) and close(back[1], x_beta, scale)


@settings(deadline=None)  # the first example may load compiled kernels from the cache
@given(finite, finite, st.floats(min_value=1e-3, max_value=1e3))
def test_voltage_limit_keeps_the_d_axis_first_and_the_bound(u_d, u_q, u_max):
    d, q, saturated = limit_voltage_d_first(u_d, u_q, u_max)
    assert saturated == (math.hypot(u_d, u_q) > u_max)
    if not saturated:
        assert (d, q) == (u_d, u_q)
        return
    assert math.hypot(d, q) <= u_max * (1.0 + 1e-12)
    assert d == max(-u_max, min(u_max, u_d))  # d gets what it asks, up to the whole limit
    assert q == 0.0 or math.copysign(1.0, q) == math.copysign(1.0, u_q)
    assert abs(q) <= abs(u_q)
    if abs(u_d) < u_max:
        assert math.isclose(math.hypot(d, q), u_max, rel_tol=1e-9)  # q takes all that is left


def test_voltage_limit_in_the_linear_modulation_range():
    u_max = 540.0 / math.sqrt(3.0)
    assert limit_voltage_d_first(300.0, 400.0, u_max) == (300.0, math.sqrt(u_max**2 - 300.0**2), True)
    assert limit_voltage_d_first(-400.0, 10.0, u_max) == (-u_max, 0.0, True)
    assert limit_voltage_d_first(100.0, -200.0, u_max) == (100.0, -200.0, False)
