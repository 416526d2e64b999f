"""Generic adaptive backstepping law: η → 0 on an exactly known plant; dead zone, projection, ε floor."""

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.integrate import solve_ivp

from controllers.backstepping import AdaptiveBackstepping, BacksteppingGains, SampledBackstepping, StrictFeedbackModel
from hil.paper.manipulator import ManipulatorPars


def manipulator():
    """control-law.md §3 with nominal data: x1 = q, x2 = q', x3 = τ."""
    return ManipulatorPars().model()


def gains3(**kw):
    base = dict(k=(1.0, 1.0, 1.0), d=(0.1, 0.1), w=(0.1, 0.1), xi=(1.0, 1.0), r=(1.0, 1.0, 1.0))
    base.update(kw)
    return BacksteppingGains(**base)


def closed_loop(law, plant, x0, x_d, x_d_dot, t_end):
    def rhs(t, s):
        n = law.n
        u, dz = law.rhs(t, s[:n], x_d(t), x_d_dot(t), s[n:])
        return plant.rates(s[:n], u) + dz

    z0 = law.initial_state(0.0, x0, x_d(0.0), x_d_dot(0.0))
    return solve_ivp(rhs, (0.0, t_end), list(x0) + z0, method="LSODA", rtol=1e-9, atol=1e-11, dense_output=True)


def test_exact_model_drives_eta_to_zero_in_continuous_time():
    model = manipulator()
    law = AdaptiveBackstepping(model, gains3())
    sol = closed_loop(law, model, [0.0, 0.0, 0.0], math.sin, math.cos, 20.0)
    assert sol.status == 0
    etas = []
    for t in np.linspace(0.0, 20.0, 2001):
        s = sol.sol(t)
        eta, e = law.tracking(t, s[:3], math.sin(t), math.cos(t), s[3:])
        assert max(abs(e_i) for e_i in e) < 0.1
        etas.append(abs(eta[0]))
    early, late = max(etas[:100]), max(etas[-200:])
    assert early > 1e-3
    assert late < 0.05 * early


@settings(max_examples=8, deadline=None)
@given(k=st.floats(min_value=1.0, max_value=4.0), a=st.floats(min_value=-2.0, max_value=2.0),
       b=st.floats(min_value=0.5, max_value=2.0), x0=st.floats(min_value=-1.0, max_value=1.0))
def test_two_state_plant_with_known_model_converges(k, a, b, x0):
    """x1' = b x2 + a sin x1, x2' = u − x2 with Δf = 0: |η_1| shrinks by 20× over 15 s for any k, a, b, x0."""
    model = StrictFeedbackModel(f=(lambda x: a * math.sin(x[0]), lambda x: -x[1]), g=(lambda x: b, lambda x: 1.0))
    law = AdaptiveBackstepping(model, BacksteppingGains(k=(k, k), d=(0.5,), w=(0.5,), xi=(5.0,), r=(1.0, 1.0)))
    sol = closed_loop(law, model, [x0, 0.0], lambda t: 0.5, lambda t: 0.0, 15.0)
    eta0 = abs(x0 - 0.5)
    late = max(abs(sol.sol(t)[0] - 0.5) for t in np.linspace(12.0, 15.0, 31))
    assert late < 0.05 * eta0 + 1e-6


def test_sampled_law_tracks_like_continuous_time_and_keeps_barrier():
    model = manipulator()
    ctl = SampledBackstepping(model, gains3(eps_floor=0.05))
    x, ts, sub = [0.0, 0.0, 0.0], 1e-3, 4
    h = ts / sub
    late = 0.0
    for k in range(10000):
        t = k * ts
        u = ctl.step(x, math.sin(t), math.cos(t), ts)
        assert all(abs(e) < 0.1 for e in ctl.e)
        if t > 8.0:
            late = max(late, abs(ctl.eta[0]))
        for _ in range(sub):
            k1 = model.rates(x, u)
            k2 = model.rates([xi + 0.5 * h * ki for xi, ki in zip(x, k1)], u)
            k3 = model.rates([xi + 0.5 * h * ki for xi, ki in zip(x, k2)], u)
            k4 = model.rates([xi + h * ki for xi, ki in zip(x, k3)], u)
            x = [xi + h / 6.0 * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]
    assert late < 0.02


def test_dead_zone_freezes_and_projection_bounds_theta_hat():
    law = AdaptiveBackstepping(manipulator(), gains3(dead_zone=0.2, theta_max=0.5))
    assert law.adaptation_rates([0.1, 5.0, 5.0], [0.0, 0.0, 0.0], 1.0) == [0.0, 0.0, 0.0]
    rates = law.adaptation_rates([0.3, 2.0, 1.0], [0.0, 0.5, 0.0], 1.0)
    assert rates[1] == 0.0
    assert math.isclose(rates[0], 0.09 / math.sqrt(0.09 + 1.0))
    assert math.isclose(rates[2], 1.0 / math.sqrt(2.0))
    ctl = SampledBackstepping(manipulator(), gains3(theta_max=0.5, eps_floor=0.05))
    for k in range(3000):
        ctl.step([1.0, 0.0, 0.0], 0.0, 0.0, 1e-3)
    assert max(ctl.theta_hat) <= 0.5 and max(ctl.theta_hat) == 0.5


def test_epsilon_has_floor():
    gains = gains3(o=1.0, lam=1.0, eps_floor=0.05)
    assert gains.epsilon(0.0) == 1.0
    assert math.isclose(gains.epsilon(1.0), 0.5)
    assert gains.epsilon(100.0) == 0.05


def test_initial_state_starts_filters_on_their_input():
    model = manipulator()
    law = AdaptiveBackstepping(model, gains3())
    z0 = law.initial_state(0.0, [0.2, 0.1, 0.0], 0.0, 1.0)
    _, e = law.tracking(0.0, [0.2, 0.1, 0.0], 0.0, 1.0, z0)
    assert max(abs(e_i) for e_i in e) < 1e-12
    assert z0[2:] == [0.0, 0.0, 0.0]


@pytest.mark.parametrize("kw", [dict(k=(1.0,)), dict(d=(0.05, 0.1)), dict(r=(1.0, 0.0, 1.0)), dict(eps_floor=-1.0)])
def test_gains_are_validated(kw):
    with pytest.raises(ValueError):
        gains3(**kw)
