"""PmsmPars: the default machine, validation naming the field, deviated copies."""

from __future__ import annotations

import dataclasses
import math

import pytest

from plant_emulator.params import MAX_MECHANICAL_TIME_S, ParameterError, PmsmPars, default_pmsm


def test_default_machine_is_motulators_2kw2_ipmsm():
    p = default_pmsm()
    assert (p.n_p, p.R_s, p.L_d, p.L_q, p.psi_f, p.J, p.u_dc) == (3, 3.6, 0.036, 0.051, 0.545, 0.015, 540.0)
    assert (p.i_max, p.tau_rated) == (9.12, 14.0)
    assert p.u_max == pytest.approx(540.0 / math.sqrt(3.0))
    # friction loss at 1500 rpm is 1 % of 2.2 kW
    omega_rated = 1500.0 * 2.0 * math.pi / 60.0
    assert p.B * omega_rated**2 == pytest.approx(22.0)
    assert p.i_trip > p.i_max and p.omega_m_trip > p.omega_m_max > omega_rated


def test_rated_torque_reachable_at_rated_speed_within_linear_range():
    """At 1500 rpm and 14 N·m with i_d = 0 the steady-state voltage stays inside u_dc/√3."""
    p = default_pmsm()
    omega_e = p.n_p * 1500.0 * 2.0 * math.pi / 60.0
    i_q = p.tau_rated / (1.5 * p.n_p * p.psi_f)
    u_d = -omega_e * p.L_q * i_q
    u_q = p.R_s * i_q + omega_e * p.psi_f
    assert i_q < p.i_max
    assert math.hypot(u_d, u_q) < p.u_max


def test_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        default_pmsm().J = 1.0


@pytest.mark.parametrize(
    "field, value",
    [("R_s", -1.0), ("L_d", 0.0), ("L_q", float("nan")), ("psi_f", float("inf")), ("J", "0.015"),
     ("B", -1e-3), ("u_dc", True), ("n_p", 0), ("n_p", 2.0), ("i_trip", 5.0), ("omega_m_trip", 100.0)],
)
def test_non_physical_value_names_the_field(field, value):
    with pytest.raises(ParameterError) as info:
        dataclasses.replace(default_pmsm(), **{field: value})
    assert info.value.field == field
    assert field in str(info.value)


def test_the_spin_up_time_is_full_torque_to_top_speed_and_a_flywheel_rig_is_allowed():
    machine = default_pmsm()
    assert machine.tau_full == pytest.approx(1.5 * machine.n_p * machine.psi_f * machine.i_max)
    assert machine.spin_up_time_s == pytest.approx(machine.J * machine.omega_m_max / machine.tau_full)  # 0.126 s
    assert dataclasses.replace(machine, J=1500.0).spin_up_time_s > MAX_MECHANICAL_TIME_S  # a test rig holding speed


def test_zero_friction_allowed():
    assert dataclasses.replace(default_pmsm(), B=0.0).B == 0.0


def test_deviated_multiplies_named_fields_only():
    p = default_pmsm()
    q = p.deviated(J=1.1, psi_f=0.9)
    assert q.J == pytest.approx(0.0165) and q.psi_f == pytest.approx(0.4905)
    assert dataclasses.replace(q, J=p.J, psi_f=p.psi_f) == p
    assert isinstance(q, PmsmPars)


@pytest.mark.parametrize("factors", [{"X": 1.1}, {"n_p": 2}, {"J": 0.0}, {"L_d": -1.0}, {"R_s": float("nan")}])
def test_deviated_rejects_bad_factors(factors):
    (name,) = factors
    with pytest.raises(ParameterError) as info:
        default_pmsm().deviated(**factors)
    assert info.value.field == name
