"""Sensor models: ideal pass-through, offsets, ADC quantisation, noise statistics and determinism, encoder."""

from __future__ import annotations

import math
import statistics

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant_emulator.model import PmsmModel
from plant_emulator.params import default_pmsm
from plant_emulator.sensors import SensorCfg, SensorModel

PARS = default_pmsm()


def machine(i_d=1.0, i_q=4.0, omega_m=80.0, theta_e=0.6) -> PmsmModel:
    model = PmsmModel(PARS)
    model.reset(i_d=i_d, i_q=i_q, omega_m=omega_m, theta_e=theta_e)
    return model


def test_ideal_sensors_return_the_truth():
    model = machine()
    i_a, i_b, _ = model.phase_currents()
    assert SensorModel(SensorCfg()).measure(model) == (i_a, i_b, model.theta_e, model.omega_m)


def test_offsets_add():
    model = machine()
    i_a, i_b, _ = model.phase_currents()
    m_a, m_b, _, _ = SensorModel(SensorCfg(current_offset_a=0.1, current_offset_b=-0.2)).measure(model)
    assert m_a == pytest.approx(i_a + 0.1) and m_b == pytest.approx(i_b - 0.2)


@settings(deadline=None)  # the first example may load compiled kernels from the cache
@given(st.floats(-10.0, 10.0), st.floats(-10.0, 10.0), st.floats(-math.pi, math.pi))
def test_adc_quantisation_rounds_to_the_lsb(i_d, i_q, theta_e):
    lsb = 0.01
    model = machine(i_d, i_q, 0.0, theta_e)
    i_a, i_b, _ = model.phase_currents()
    m_a, m_b, _, _ = SensorModel(SensorCfg(current_lsb=lsb)).measure(model)
    for measured, true in ((m_a, i_a), (m_b, i_b)):
        assert abs(measured - true) <= lsb / 2 + 1e-12
        assert measured / lsb == pytest.approx(round(measured / lsb), abs=1e-9)


def test_noise_has_the_configured_std_and_is_seeded():
    cfg = SensorCfg(current_noise_std=0.05, speed_noise_std=0.5)
    model = machine()
    i_a_true = model.phase_currents()[0]
    sensor = SensorModel(cfg, seed=3)
    samples = [sensor.measure(model) for _ in range(4000)]
    errors_a = [s[0] - i_a_true for s in samples]
    errors_w = [s[3] - model.omega_m for s in samples]
    assert statistics.fmean(errors_a) == pytest.approx(0.0, abs=0.005)
    assert statistics.stdev(errors_a) == pytest.approx(0.05, rel=0.05)
    assert statistics.stdev(errors_w) == pytest.approx(0.5, rel=0.05)
    again = SensorModel(cfg, seed=3)
    assert [again.measure(model) for _ in range(10)] == samples[:10]
    other = SensorModel(cfg, seed=4)
    assert [other.measure(model) for _ in range(10)] != samples[:10]
    sensor.reset(3)
    assert sensor.measure(model) == samples[0]


@settings(deadline=None)  # the first example may load compiled kernels from the cache
@given(st.floats(-math.pi, math.pi))
def test_encoder_floors_the_angle_to_its_count(theta_e):
    counts = 4096
    q = 2.0 * math.pi * PARS.n_p / counts
    _, _, measured, _ = SensorModel(SensorCfg(encoder_counts=counts)).measure(machine(theta_e=theta_e))
    assert 0.0 <= theta_e - measured < q + 1e-12
    assert measured / q == pytest.approx(round(measured / q), abs=1e-9)


def test_encoder_speed_within_one_count_per_sample():
    counts, ts, omega_m = 2048, 1e-3, 101.3
    model = machine(i_d=0.0, i_q=0.0, omega_m=omega_m)
    model.set_pars(PARS.deviated(J=1e6))  # constant speed
    sensor = SensorModel(SensorCfg(encoder_counts=counts, speed_source="encoder"))
    resolution = 2.0 * math.pi / (counts * ts)
    first = sensor.measure(model)[3]
    assert first == omega_m
    speeds = []
    for _ in range(200):
        model.step(0.0, 0.0, 0.0, ts)
        speeds.append(sensor.measure(model)[3])
    assert max(abs(w - model.omega_m) for w in speeds) <= resolution * (1.0 + 1e-9)
    assert statistics.fmean(speeds) == pytest.approx(model.omega_m, abs=resolution / 10)
    # a repeated sample without time passing repeats the estimate
    assert sensor.measure(model)[3] == speeds[-1]


@pytest.mark.parametrize(
    "kwargs",
    [{"current_noise_std": -0.1}, {"current_lsb": float("nan")}, {"encoder_counts": -1},
     {"speed_source": "tacho"}, {"speed_source": "encoder"}, {"current_offset_a": float("inf")}],
)
def test_bad_sensor_settings(kwargs):
    with pytest.raises(ValueError):
        SensorCfg(**kwargs)
