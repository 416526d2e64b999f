"""Clarke/Park transforms (amplitude-invariant) and voltage limiting."""

import math

from hypothesis import given, strategies as st

from controllers.transforms import clarke, inverse_clarke, inverse_park, limit_voltage, park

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


@given(finite, finite)
def test_clarke_round_trip(i_a, i_b):
    a, b, c = inverse_clarke(*clarke(i_a, i_b))
    scale = abs(i_a) + abs(i_b)
    assert close(a, i_a, scale) and close(b, i_b, scale) and close(c, -i_a - i_b, scale)


@given(finite, finite, angle)
def test_park_round_trip_and_norm(x_alpha, x_beta, theta):
    x_d, x_q = park(x_alpha, x_beta, theta)
    scale = abs(x_alpha) + abs(x_beta)
    assert close(math.hypot(x_d, x_q), math.hypot(x_alpha, x_beta), scale)
    back = inverse_park(x_d, x_q, theta)
    assert close(back[0], x_alpha, scale) and close(back[1], x_beta, scale)


@given(finite, finite, st.floats(min_value=1e-3, max_value=1e3))
def test_limit_voltage_keeps_direction_and_bound(u_x, u_y, u_max):
    x, y, saturated = limit_voltage(u_x, u_y, u_max)
    magnitude = math.hypot(u_x, u_y)
    assert saturated == (magnitude > u_max)
    if saturated:
        assert math.isclose(math.hypot(x, y), u_max, rel_tol=1e-12)
        assert abs(x * u_y - y * u_x) <= 1e-9 * magnitude * u_max  # parallel
        assert x * u_x + y * u_y > 0.0  # same direction
    else:
        assert (x, y) == (u_x, u_y)


def test_limit_voltage_to_linear_modulation_range():
    u_max = 540.0 / math.sqrt(3.0)
    x, y, saturated = limit_voltage(300.0, 400.0, u_max)
    assert saturated and math.isclose(x, 0.6 * u_max) and math.isclose(y, 0.8 * u_max)
