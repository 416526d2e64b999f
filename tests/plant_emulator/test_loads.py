"""Load profiles: torque(t, omega_m) per profile."""

from __future__ import annotations

import pytest

from plant_emulator.loads import ConstantLoad, PeriodicLoad, RampLoad, SpeedProportionalLoad, StepLoad


def test_constant():
    load = ConstantLoad(3.5)
    assert load.torque(0.0, 0.0) == load.torque(10.0, -100.0) == 3.5
    assert load.event_times() == ()


def test_step_switches_at_t_step():
    load = StepLoad(t_step=1.0, tau_after=14.0, tau_before=2.0)
    assert load.torque(0.999, 50.0) == 2.0
    assert load.torque(1.0, 50.0) == 14.0
    assert load.event_times() == (1.0,)


def test_a_step_of_zero_size_is_no_load_event():
    """A campaign axis torque_after = 0 with torque_before = 0: nothing changes, so no load-dip window (null
    load_peak_dev_true) and no end to the set-point's settling window at t_step."""
    assert StepLoad(t_step=1.0, tau_after=0.0).event_times() == ()
    assert StepLoad(t_step=1.0, tau_after=5.0, tau_before=5.0).event_times() == ()


def test_ramp_rises_with_slope_and_clips():
    load = RampLoad(slope=10.0, t_start=0.5, tau_start=1.0, tau_limit=6.0)
    assert load.torque(0.2, 0.0) == 1.0
    assert load.torque(0.8, 0.0) == pytest.approx(4.0)
    assert load.torque(5.0, 0.0) == 6.0
    assert RampLoad(slope=-10.0, tau_limit=6.0).torque(2.0, 0.0) == -6.0


def test_speed_proportional():
    load = SpeedProportionalLoad(coefficient=0.05, tau_offset=1.0)
    assert load.torque(0.0, 100.0) == pytest.approx(6.0)
    assert load.torque(0.0, -100.0) == pytest.approx(-4.0)


def test_periodic_is_its_offset_before_t_start_then_a_sine_about_it():
    load = PeriodicLoad(amplitude=2.0, frequency_hz=25.0, tau_offset=7.0, t_start=1.0)
    assert load.torque(0.999, 50.0) == 7.0 and load.torque(1.0, 50.0) == 7.0
    assert load.torque(1.01, 50.0) == pytest.approx(9.0)     # a quarter period: the crest
    assert load.torque(1.03, -50.0) == pytest.approx(5.0)    # three quarters: the trough, whatever the speed
    assert load.event_times() == ()


def test_a_periodic_load_needs_a_positive_frequency():
    from hil.config.scenario import load_scenario
    from hil.errors import ConfigError

    s = load_scenario("speed-step", {"load": {"profile": "periodic", "amplitude": 2.0, "frequency_hz": 25.0}})
    assert s.plant.load == PeriodicLoad(amplitude=2.0, frequency_hz=25.0)
    with pytest.raises(ConfigError, match=r"load.frequency_hz\): must be > 0"):
        load_scenario("speed-step", {"load": {"profile": "periodic", "amplitude": 2.0, "frequency_hz": 0.0}})
