"""PmsmModel against scipy's LSODA on a 2-s closed-loop-like run, plus closed-form checks."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant_emulator.model import H_MAX_DEFAULT, PmsmModel
from plant_emulator.params import default_pmsm

PARS = default_pmsm()
DURATION_S = 2.0


def load_torque(t: float) -> float:
    """Rated load step at 1 s."""
    return PARS.tau_rated if t >= 1.0 else 0.0


class SampledFoc:
    """A plain sampled FOC producing the voltage sequence: speed PI → i_q*, dq current PIs with decoupling.

    Speed reference ramps 0 → 150 rad/s over 0.5 s; i_d* = −2 A during [1.2, 1.6) s to exercise the
    reluctance torque and the d axis.
    """

    def __init__(self, ts: float) -> None:
        p = PARS
        a_c = 2.0 * math.pi * 200.0
        a_w = 2.0 * math.pi * 10.0
        self.ts = ts
        self.kp_d, self.kp_q, self.ki_c = a_c * p.L_d, a_c * p.L_q, a_c * p.R_s
        self.kp_w = p.J * a_w / (1.5 * p.n_p * p.psi_f)
        self.ki_w = self.kp_w * a_w / 5.0
        self.x_d = self.x_q = self.x_w = 0.0

    def __call__(self, t: float, i_d: float, i_q: float, omega_m: float, theta_e: float) -> tuple[float, float]:
        p = PARS
        omega_m_ref = 150.0 * min(t / 0.5, 1.0)
        i_d_ref = -2.0 if 1.2 <= t < 1.6 else 0.0
        e_w = omega_m_ref - omega_m
        i_q_ref = self.kp_w * e_w + self.x_w
        if abs(i_q_ref) < p.i_max:
            self.x_w += self.ki_w * e_w * self.ts
        i_q_ref = max(-p.i_max, min(p.i_max, i_q_ref))
        omega_e = p.n_p * omega_m
        e_d, e_q = i_d_ref - i_d, i_q_ref - i_q
        u_d = self.kp_d * e_d + self.x_d - omega_e * p.L_q * i_q
        u_q = self.kp_q * e_q + self.x_q + omega_e * (p.L_d * i_d + p.psi_f)
        self.x_d += self.ki_c * e_d * self.ts
        self.x_q += self.ki_c * e_q * self.ts
        angle = theta_e + 0.5 * omega_e * self.ts
        c, s = math.cos(angle), math.sin(angle)
        u_alpha, u_beta = u_d * c - u_q * s, u_d * s + u_q * c
        scale = min(1.0, p.u_max / max(math.hypot(u_alpha, u_beta), 1e-12))
        return u_alpha * scale, u_beta * scale


def reference_rhs(t, x, u_alpha, u_beta, tau_load):
    """control-law.md §4 + θ_e' = n_p ω_m, written independently of the model under test."""
    p = PARS
    i_d, i_q, omega_m, theta_e = x
    u_d = u_alpha * math.cos(theta_e) + u_beta * math.sin(theta_e)
    u_q = -u_alpha * math.sin(theta_e) + u_beta * math.cos(theta_e)
    tau_e = 1.5 * p.n_p * ((p.L_d - p.L_q) * i_d + p.psi_f) * i_q
    return [
        (u_d - p.R_s * i_d + p.n_p * omega_m * p.L_q * i_q) / p.L_d,
        (u_q - p.R_s * i_q - p.n_p * omega_m * p.L_d * i_d - p.n_p * omega_m * p.psi_f) / p.L_q,
        (tau_e - p.B * omega_m - tau_load) / p.J,
        p.n_p * omega_m,
    ]


@functools.lru_cache(maxsize=None)
def run_reference(ts: float) -> np.ndarray:
    """LSODA (rtol 1e-10) restarted at every sample so the ZOH steps are exact; rows (i_d, i_q, ω_m, θ_e)."""
    ctrl = SampledFoc(ts)
    n = int(round(DURATION_S / ts))
    x = np.zeros(4)
    out = np.zeros((n + 1, 4))
    for k in range(n):
        t = k * ts
        u_alpha, u_beta = ctrl(t, *x)
        sol = solve_ivp(reference_rhs, (t, t + ts), x, method="LSODA", rtol=1e-10,
                        atol=[1e-12, 1e-12, 1e-10, 1e-12], args=(u_alpha, u_beta, load_torque(t)))
        assert sol.success, sol.message
        x = sol.y[:, -1].copy()
        x[3] = math.remainder(x[3], 2.0 * math.pi)
        out[k + 1] = x
    return out


def run_model(ts: float, **model_kwargs) -> np.ndarray:
    model = PmsmModel(PARS, **model_kwargs)
    ctrl = SampledFoc(ts)
    n = int(round(DURATION_S / ts))
    out = np.zeros((n + 1, 4))
    for k in range(n):
        t = k * ts
        u_alpha, u_beta = ctrl(t, model.i_d, model.i_q, model.omega_m, model.theta_e)
        model.step(u_alpha, u_beta, load_torque(t), ts)
        out[k + 1] = (model.i_d, model.i_q, model.omega_m, model.theta_e)
    return out


def relative_errors(x: np.ndarray, ref: np.ndarray) -> tuple[float, float]:
    """Peak-normalised: max|i_dq − i_dq,ref| / max|i_dq,ref| and max|ω − ω_ref| / max|ω_ref|."""
    e_i = np.max(np.hypot(x[:, 0] - ref[:, 0], x[:, 1] - ref[:, 1])) / np.max(np.hypot(ref[:, 0], ref[:, 1]))
    e_w = np.max(np.abs(x[:, 2] - ref[:, 2])) / np.max(np.abs(ref[:, 2]))
    return float(e_i), float(e_w)


@pytest.fixture(scope="module", params=[1e-3, 125e-6], ids=["ts=1ms", "ts=125us"])
def case(request):
    return request.param, run_reference(request.param)


def test_reference_run_is_realistic(case):
    _, ref = case
    assert 145.0 < ref[:, 2].max() < 160.0
    assert 5.0 < np.max(np.hypot(ref[:, 0], ref[:, 1])) < PARS.i_max
    assert ref[:, 0].min() < -1.9
    assert abs(ref[-1, 2] - 150.0) < 1.0


def test_default_substep_matches_lsoda_within_1e_6(case):
    ts, ref = case
    x = run_model(ts)
    e_i, e_w = relative_errors(x, ref)
    assert e_i < 1e-6
    assert e_w < 1e-6
    theta_err = np.abs(np.remainder(x[:, 3] - ref[:, 3] + math.pi, 2.0 * math.pi) - math.pi)
    assert theta_err.max() < 1e-5


def test_coarser_substep_fails_the_bound():
    """Four times the default sub-step misses 1e-6: the comparison is sharp enough to catch a bad integrator."""
    ts = 1e-3
    e_i, _ = relative_errors(run_model(ts, h_max=4 * H_MAX_DEFAULT), run_reference(ts))
    assert e_i > 1e-6


def test_default_substeps_per_sample():
    model = PmsmModel(PARS)
    model.step(0.0, 0.0, 0.0, 1e-3)
    assert model._n_cached == 8
    model.step(0.0, 0.0, 0.0, 125e-6)
    assert model._n_cached == 1
    fixed = PmsmModel(PARS, substeps=3)
    fixed.step(0.0, 0.0, 0.0, 1e-3)
    assert fixed._n_cached == 3


def test_standstill_d_axis_step_is_first_order_lag():
    """θ_e = 0, u_α = U: i_q and τ_e stay 0, so the rotor stays put and i_d = U/R (1 − e^{−R t / L_d})."""
    model = PmsmModel(PARS)
    u = 20.0
    for _ in range(20):
        model.step(u, 0.0, 0.0, 1e-3)
    expected = u / PARS.R_s * (1.0 - math.exp(-PARS.R_s * 0.02 / PARS.L_d))
    assert model.i_d == pytest.approx(expected, rel=1e-9)
    assert model.i_q == 0.0 and model.omega_m == 0.0 and model.theta_e == 0.0


def test_coast_down_against_load_and_friction():
    """Magnet flux ≈ 0 and u = 0 keep i_dq ≈ 0, so J ω' = −B ω − τ_L: ω = (ω_0 + τ_L/B) e^{−B t/J} − τ_L/B."""
    pars = PARS.deviated(psi_f=1e-12)
    model = PmsmModel(pars)
    omega0, tau_load = 100.0, 0.05
    model.reset(omega_m=omega0)
    for _ in range(1000):
        model.step(0.0, 0.0, tau_load, 1e-3)
    tau_b = tau_load / pars.B
    expected = (omega0 + tau_b) * math.exp(-pars.B / pars.J * 1.0) - tau_b
    assert model.omega_m == pytest.approx(expected, rel=1e-9)


def test_tau_e_includes_reluctance_torque():
    model = PmsmModel(PARS)
    model.reset(i_d=-2.0, i_q=5.0)
    expected = 1.5 * 3 * (0.545 * 5.0 + (0.036 - 0.051) * -2.0 * 5.0)
    assert model.tau_e == pytest.approx(expected, rel=1e-12)


def test_phase_currents_amplitude_invariant():
    model = PmsmModel(PARS)
    model.reset(i_d=1.0, i_q=4.0, theta_e=0.7)
    i_a, i_b, i_c = model.phase_currents()
    assert i_a + i_b + i_c == pytest.approx(0.0, abs=1e-12)
    peak = math.hypot(1.0, 4.0)
    assert max(abs(i_a), abs(i_b), abs(i_c)) <= peak + 1e-12
    assert i_a == pytest.approx(peak * math.cos(0.7 + math.atan2(4.0, 1.0)), rel=1e-12)


@pytest.mark.parametrize(
    "state, expected",
    [({"i_q": 9.0}, ""), ({"i_d": -10.0, "i_q": 10.0}, "over_current"), ({"omega_m": -240.0}, "over_speed"),
     ({"omega_m": 200.0}, ""), ({"i_d": float("nan")}, "non_finite")],
)
def test_trip(state, expected):
    model = PmsmModel(PARS)
    model.reset(**state)
    assert model.trip() == expected


def test_theta_wrapped():
    model = PmsmModel(PARS)
    model.reset(theta_e=7.0)
    assert model.theta_e == pytest.approx(7.0 - 2.0 * math.pi)
    model.reset(omega_m=150.0)
    for _ in range(500):
        model.step(0.0, 0.0, 0.0, 1e-3)
        assert -math.pi <= model.theta_e <= math.pi


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), float("inf")])
def test_bad_dt_rejected(dt):
    with pytest.raises(ValueError, match="dt"):
        PmsmModel(PARS).step(0.0, 0.0, 0.0, dt)


@pytest.mark.parametrize("kwargs", [{"substeps": 0}, {"substeps": 1.5}, {"h_max": 0.0}, {"h_max": float("nan")}])
def test_bad_integrator_settings_rejected(kwargs):
    with pytest.raises(ValueError):
        PmsmModel(PARS, **kwargs)
