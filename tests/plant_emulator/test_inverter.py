"""Averaged inverter: circle (linear range) and hexagon limits, saturation report, non-finite commands."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant_emulator.inverter import Inverter

U_DC = 540.0
U_MAX = U_DC / math.sqrt(3.0)
volts = st.floats(-2000.0, 2000.0)


def test_inside_linear_range_passes_unchanged():
    inv = Inverter(U_DC)
    assert inv.apply(100.0, -200.0) == (100.0, -200.0)
    assert not inv.saturated and inv.saturated_count == 0


def test_outside_is_scaled_onto_circle_keeping_angle():
    inv = Inverter(U_DC)
    u_alpha, u_beta = inv.apply(600.0, 800.0)
    assert math.hypot(u_alpha, u_beta) == pytest.approx(U_MAX)
    assert math.atan2(u_beta, u_alpha) == pytest.approx(math.atan2(800.0, 600.0))
    assert inv.saturated and inv.saturated_count == 1


@settings(deadline=None)  # the first example may load compiled kernels from the cache
@given(volts, volts)
def test_circle_never_exceeds_u_dc_over_sqrt3(u_alpha, u_beta):
    out = Inverter(U_DC).apply(u_alpha, u_beta)
    assert math.hypot(*out) <= U_MAX * (1.0 + 1e-12)


@settings(deadline=None)  # the first example may load compiled kernels from the cache
@given(volts, volts)
def test_hexagon_phase_voltages_fit_the_dc_link(u_alpha, u_beta):
    """Inside the hexagon every line-to-line voltage (amplitude-invariant) stays within ±u_dc."""
    inv = Inverter(U_DC, "hexagon")
    a, b = inv.apply(u_alpha, u_beta)
    u_a, u_b = a, -0.5 * a + math.sqrt(3.0) / 2.0 * b
    u_c = -u_a - u_b
    assert max(abs(u_a - u_b), abs(u_b - u_c), abs(u_c - u_a)) <= U_DC * (1.0 + 1e-9)


def test_hexagon_corner_and_edge():
    inv = Inverter(U_DC, "hexagon")
    assert inv.max_amplitude(0.0) == pytest.approx(2.0 * U_DC / 3.0)
    assert inv.max_amplitude(math.pi / 6.0) == pytest.approx(U_MAX)
    assert inv.max_amplitude(-math.pi / 3.0) == pytest.approx(2.0 * U_DC / 3.0)
    assert inv.apply(340.0, 0.0) == (340.0, 0.0)
    assert not inv.saturated


@pytest.mark.parametrize("command", [(float("nan"), 0.0), (0.0, float("inf"))])
def test_non_finite_command_applies_zero(command):
    inv = Inverter(U_DC)
    assert inv.apply(*command) == (0.0, 0.0)
    assert inv.nonfinite_count == 1


@pytest.mark.parametrize("kwargs", [{"u_dc": 0.0}, {"u_dc": float("nan")}, {"u_dc": 540.0, "limit": "square"}])
def test_bad_settings(kwargs):
    with pytest.raises(ValueError):
        Inverter(**kwargs)
