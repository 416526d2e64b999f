"""The d-current reference block (controllers/field_weakening.py): MTPA, field weakening, the q limit."""

import math

import pytest
from hypothesis import given, settings, strategies as st

from controllers.field_weakening import d_current_reference, q_current_limit
from plant_emulator.params import default_pmsm

M = default_pmsm()
U_MAX = M.u_dc / math.sqrt(3.0)
U_FW = 0.9 * U_MAX


def torque(i_d: float, i_q: float) -> float:
    return 1.5 * M.n_p * (M.psi_f + (M.L_d - M.L_q) * i_d) * i_q


@given(i_q=st.floats(min_value=0.0, max_value=M.i_max))
def test_mtpa_is_the_stationary_point_of_torque_per_ampere(i_q):
    i_d = d_current_reference(i_q, 0.0, M.psi_f, M.L_d, M.L_q, M.i_max, True, False, U_FW)
    assert -M.i_max <= i_d <= 0.0
    assert M.psi_f * i_d + (M.L_q - M.L_d) * (i_q * i_q - i_d * i_d) == pytest.approx(0.0, abs=1e-9)
    assert d_current_reference(-i_q, 0.0, M.psi_f, M.L_d, M.L_q, M.i_max, True, False, U_FW) == i_d


def test_mtpa_gives_the_most_torque_for_its_current_magnitude_at_rated_current():
    i_q = M.i_max
    i_d = d_current_reference(i_q, 0.0, M.psi_f, M.L_d, M.L_q, M.i_max, True, False, U_FW)
    assert i_d == pytest.approx(-2.16, abs=0.01)
    current, angle = math.hypot(i_d, i_q), math.atan2(-i_d, i_q)
    others = [torque(-current * math.sin(angle + d), current * math.cos(angle + d)) for d in (-0.05, -0.01, 0.01, 0.05)]
    assert torque(i_d, i_q) > max(others)
    assert torque(i_d, i_q) > torque(0.0, current) * 1.01  # 3 % more than i_d = 0 at the same current


@settings(max_examples=200)
@given(omega_m=st.floats(min_value=1.0, max_value=400.0), i_q=st.floats(min_value=-3 * M.i_max, max_value=3 * M.i_max))
def test_field_weakening_keeps_the_current_on_the_circle_and_the_voltage_on_its_ellipse(omega_m, i_q):
    omega_e = M.n_p * omega_m
    i_d = d_current_reference(i_q, omega_e, M.psi_f, M.L_d, M.L_q, M.i_max, False, True, U_FW)
    i_q_max = q_current_limit(M.i_max, i_d)
    i_q_ref = max(-i_q_max, min(i_q_max, i_q))
    assert -M.i_max <= i_d <= 0.0 and math.hypot(i_d, i_q_ref) <= M.i_max * (1 + 1e-12)
    flux = U_FW / omega_e
    voltage_flux = math.hypot(M.L_d * i_d + M.psi_f, M.L_q * i_q_ref)
    if i_d > -M.i_max and voltage_flux > 1e-9 + flux:  # only where no current can meet the ellipse
        pytest.fail(f"|ψ_dq| = {voltage_flux} > {flux} at ω_m = {omega_m}, i_q = {i_q}: i_d* = {i_d}")
    if i_d < 0.0:  # weakened no more than the voltage asks
        assert voltage_flux == pytest.approx(flux, rel=1e-6) or i_d == -M.i_max


def test_below_base_speed_and_with_both_off_the_d_reference_is_zero_and_the_q_limit_i_max():
    assert d_current_reference(M.i_max, M.n_p * 100.0, M.psi_f, M.L_d, M.L_q, M.i_max, False, True, U_FW) == 0.0
    assert d_current_reference(M.i_max, M.n_p * 300.0, M.psi_f, M.L_d, M.L_q, M.i_max, False, False, U_FW) == 0.0
    assert q_current_limit(M.i_max, 0.0) == M.i_max
