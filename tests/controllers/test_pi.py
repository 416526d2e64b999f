"""PI controller with back-calculation anti-windup."""

import math

import pytest

from controllers.pi import PiController, PiPars


def run(pi, error, limit, steps, dt=1e-3):
    for _ in range(steps):
        u = pi.output(error)
        u_applied = max(-limit, min(limit, u))
        pi.update(error, u, u_applied, dt)
    return u_applied


def test_unsaturated_pi_is_textbook():
    pi = PiController(PiPars(kp=2.0, ki=10.0))
    assert pi.output(0.5) == 1.0
    for _ in range(100):
        u = pi.output(0.5)
        pi.update(0.5, u, u, 1e-3)
    assert math.isclose(pi.integral, 10.0 * 0.5 * 0.1)
    assert math.isclose(pi.output(0.5), 1.0 + 0.5)


def test_integrator_does_not_wind_up_while_saturated():
    pi = PiController(PiPars(kp=1.0, ki=10.0))
    run(pi, 1.0, limit=2.0, steps=5000)
    # back-calculation: I' = k_i (e + (u_sat − u)/k_p) = k_i (2 − I) → I → 2 (the limit), not k_i·e·t = 50
    assert math.isclose(pi.integral, 2.0, rel_tol=1e-6)
    # the error reverses: the output leaves the limit at once
    assert pi.output(-1.0) < 2.0


def test_without_saturation_feedback_it_would_wind_up():
    pi = PiController(PiPars(kp=1.0, ki=10.0))
    for _ in range(5000):
        u = pi.output(1.0)
        pi.update(1.0, u, u, 1e-3)
    assert pi.integral > 40.0


def test_recovery_after_saturation_is_fast():
    pi = PiController(PiPars(kp=1.0, ki=10.0))
    run(pi, 1.0, limit=2.0, steps=5000)
    steps = 0
    while pi.output(-0.5) > 0.0 and steps < 10000:
        u = pi.output(-0.5)
        pi.update(-0.5, u, max(-2.0, min(2.0, u)), 1e-3)
        steps += 1
    assert steps < 400


@pytest.mark.parametrize("kp,ki", [(0.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (math.inf, 1.0)])
def test_bad_gains_rejected(kp, ki):
    with pytest.raises(ValueError):
        PiPars(kp=kp, ki=ki)
