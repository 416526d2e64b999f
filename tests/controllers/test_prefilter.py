"""Speed set-point prefilter: exact critically damped response, smooth ω_ref and its derivative."""

import math

import pytest

from hil.config.controllers import build_prefilter
from controllers.prefilter import PrefilterPars, SpeedPrefilter
from hil.errors import ConfigError


def step_response(bandwidth, height, dt, t_end):
    pf = SpeedPrefilter(PrefilterPars(bandwidth))
    return [(k * dt, *pf.step(height, dt)) for k in range(1, int(round(t_end / dt)) + 1)]


def test_step_response_is_exact_and_monotonic():
    w, height = 20.0, 100.0
    rows = step_response(w, height, 1e-3, 1.0)
    previous = 0.0
    for t, omega_ref, omega_ref_dot in rows:
        exact = height * (1.0 - (1.0 + w * t) * math.exp(-w * t))
        exact_dot = height * w * w * t * math.exp(-w * t)
        assert math.isclose(omega_ref, exact, rel_tol=1e-9, abs_tol=1e-9)
        assert math.isclose(omega_ref_dot, exact_dot, rel_tol=1e-9, abs_tol=1e-9)
        assert previous <= omega_ref <= height
        previous = omega_ref
    peak = max(r[2] for r in rows)
    assert math.isclose(peak, height * w / math.e, rel_tol=1e-3)
    settle = next(t for t, omega_ref, _ in rows if omega_ref >= 0.99 * height)
    assert math.isclose(settle, 6.638 / w, rel_tol=0.01)


def test_result_does_not_depend_on_sample_period():
    coarse = step_response(20.0, 50.0, 1e-3, 0.3)[-1]
    fine = step_response(20.0, 50.0, 1e-4, 0.3)[-1]
    assert math.isclose(coarse[1], fine[1], rel_tol=1e-9)
    assert math.isclose(coarse[2], fine[2], rel_tol=1e-9)


def test_derivative_is_consistent_with_the_reference():
    pf = SpeedPrefilter(PrefilterPars(15.0))
    dt = 1e-3
    prev_ref, prev_dot = pf.omega_m_ref, pf.omega_m_ref_dot
    for k in range(500):
        ref, dot = pf.step(80.0 if k < 250 else -30.0, dt)
        assert abs((ref - prev_ref) / dt - 0.5 * (dot + prev_dot)) < 0.05 * (1.0 + abs(dot))
        prev_ref, prev_dot = ref, dot


def test_reset_and_builder():
    pf = build_prefilter({"bandwidth": 10}, 1e-3)
    pf.step(100.0, 1e-3)
    pf.reset()
    assert (pf.omega_m_ref, pf.omega_m_ref_dot) == (0.0, 0.0)
    assert build_prefilter({}, 1e-3).bandwidth == PrefilterPars().bandwidth


@pytest.mark.parametrize("settings,key", [
    ({"bandwith": 10.0}, "reference.prefilter.bandwith"),
    ({"bandwidth": -1.0}, "reference.prefilter.bandwidth"),
    ({"bandwidth": "fast"}, "reference.prefilter.bandwidth"),
    ({"bandwidth": 5000.0}, "reference.prefilter.bandwidth"),
])
def test_bad_prefilter_settings_name_the_key(settings, key):
    with pytest.raises(ConfigError) as info:
        build_prefilter(settings, 1e-3)
    assert info.value.key == key
