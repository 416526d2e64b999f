"""The inverter's safe state: pulse inhibit through the diode bridge and the active short circuit.

Disable sweeps assert the phase currents (peak, decay to exactly zero, coasting); the rectifier above its
onset is checked on the onset speed, on the power it passes into the DC link, and on an independent
fine-step reference (stator flux linkages, scipy solve_ivp with one restart per diode event).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from plant_emulator.model import PmsmModel
from plant_emulator.off_state import SafeState, rectifier_onset_speed
from plant_emulator.params import default_pmsm

PARS = default_pmsm()
#: the q current that holds rated torque with i_d = 0
I_Q_RATED = PARS.tau_rated / (1.5 * PARS.n_p * PARS.psi_f)
PULSE_INHIBIT = SafeState()
ASC = SafeState("asc")
#: speeds up to the voltage limit (the rectifier onset is 190.7 rad/s)
SWEEP_SPEEDS = (20.0, 40.0, 60.0, 80.0, 120.0, 150.0, 180.0)
#: at the moment of disable: rated motoring, rated generating, and |i_dq| = i_max with field weakening
DISABLE_CURRENTS = {"motoring": (0.0, I_Q_RATED), "generating": (0.0, -I_Q_RATED), "i_max": (-4.0, -8.2)}
#: the slowest decay measured is 5.3 ms (i_max generating at 180 rad/s): the generator EMF nearly cancels u_dc
DECAY_BOUND_S = 6e-3


def disable(safe_state, omega_m, i_d, i_q, theta_e, tau_load, dt, duration, pars=PARS):
    """Step a model from the state at the moment of disable; returns (model, peak |i_dq| incl. t = 0,
    time the current became exactly 0 or None, |i_dq| per sample)."""
    model = PmsmModel(pars)
    model.reset(i_d=i_d, i_q=i_q, omega_m=omega_m, theta_e=theta_e)
    peak = math.hypot(i_d, i_q)
    t_zero = None
    magnitudes = []
    for _ in range(int(round(duration / dt))):
        model.step_off(safe_state, tau_load, dt)
        magnitude = math.hypot(model.i_d, model.i_q)
        magnitudes.append(magnitude)
        peak = max(peak, magnitude)
        if t_zero is None and model.i_d == 0.0 and model.i_q == 0.0:
            t_zero = model.t
    return model, peak, t_zero, magnitudes


# ---- safe state ---------------------------------------------------------------------------------------


def test_rectifier_onset_of_the_default_machine():
    assert rectifier_onset_speed(PARS) == pytest.approx(540.0 / (math.sqrt(3.0) * 3 * 0.545))
    assert 190.0 < rectifier_onset_speed(PARS) < 191.0


def test_safe_state_kinds():
    assert not PULSE_INHIBIT.short_circuits(1e4)
    assert ASC.short_circuits(0.0)
    above = SafeState("asc-above-speed", 150.0)
    assert above.short_circuits(150.0) and above.short_circuits(-160.0)
    assert not above.short_circuits(149.9)
    assert SafeState() == SafeState("pulse-inhibit")


@pytest.mark.parametrize("kind, threshold", [
    ("gates-off", None), ("asc-above-speed", None), ("asc-above-speed", 0.0), ("asc-above-speed", math.inf),
    ("asc-above-speed", True), ("asc", 100.0), ("pulse-inhibit", 100.0),
])
def test_bad_safe_state(kind, threshold):
    with pytest.raises(ValueError):
        SafeState(kind, threshold)


# ---- pulse inhibit: disable below the rectifier onset ------------------------------------------------------


@pytest.mark.parametrize("current", DISABLE_CURRENTS, ids=list(DISABLE_CURRENTS))
@pytest.mark.parametrize("omega_m", SWEEP_SPEEDS)
def test_disable_under_load_never_trips_and_the_current_dies(omega_m, current):
    """Every angle: |i_dq| never exceeds its value at the disable (so never i_trip), it is exactly 0 within
    DECAY_BOUND_S and stays exactly 0."""
    i_d, i_q = DISABLE_CURRENTS[current]
    tau_load = math.copysign(PARS.tau_rated, i_q)
    for theta_e in np.linspace(-math.pi, math.pi, 8, endpoint=False):
        model, peak, t_zero, magnitudes = disable(PULSE_INHIBIT, omega_m, i_d, i_q, theta_e, tau_load, 50e-6, 8e-3)
        assert peak <= math.hypot(i_d, i_q) * (1.0 + 1e-12) < PARS.i_trip
        assert t_zero is not None and t_zero <= DECAY_BOUND_S
        k_zero = int(round(t_zero / 50e-6)) - 1
        assert all(m == 0.0 for m in magnitudes[k_zero:])
        assert model.diodes.conducting == (0, 0, 0)


@pytest.mark.parametrize("omega_m", SWEEP_SPEEDS)
def test_motor_coasts_after_the_disable(omega_m):
    """Once the current is 0 only friction and load act: ω = (ω_0 + τ_L/B) e^{−B t/J} − τ_L/B, i stays 0.0."""
    model, _, t_zero, _ = disable(PULSE_INHIBIT, omega_m, 0.0, I_Q_RATED, 0.4, 2.0, 1e-3, 2e-3)
    assert t_zero == pytest.approx(1e-3)
    omega0 = model.omega_m
    tau_b = 2.0 / PARS.B
    for _ in range(200):
        model.step_off(PULSE_INHIBIT, 2.0, 1e-3)
        assert model.i_d == 0.0 and model.i_q == 0.0
    expected = (omega0 + tau_b) * math.exp(-PARS.B / PARS.J * 0.2) - tau_b
    assert model.omega_m == pytest.approx(expected, rel=1e-9)


def test_decay_is_one_turn_off_per_phase_without_chatter():
    """Rated current at 80 rad/s: three diodes conduct, one phase reaches zero and stops, then the other two
    together — observed every 5 µs: two mode changes in all, and the diode states never flip sign."""
    model = PmsmModel(PARS)
    model.reset(i_d=-1.0, i_q=I_Q_RATED, omega_m=80.0, theta_e=0.3)
    states = []
    for _ in range(400):
        model.step_off(PULSE_INHIBIT, PARS.tau_rated, 5e-6)
        if not states or model.diodes.conducting != states[-1]:
            states.append(model.diodes.conducting)
    assert [sum(1 for s in state if s) for state in states] == [3, 2, 0]
    assert all(s == states[0][k] for state in states[1:] for k, s in enumerate(state) if s)


def test_zero_current_below_the_onset_stays_exactly_zero():
    """1 % below the onset (line-to-line back-EMF peak 0.99 u_dc) nothing conducts, at any angle, for 0.2 s."""
    pars = PARS.deviated(J=1e4)  # speed held
    omega_m = 0.99 * rectifier_onset_speed(pars)
    model = PmsmModel(pars)
    model.reset(omega_m=omega_m)
    for _ in range(1600):
        model.step_off(PULSE_INHIBIT, 0.0, 125e-6)
        assert model.i_d == 0.0 and model.i_q == 0.0


# ---- pulse inhibit: the rectifier above its onset ------------------------------------------------------------


def rectifier_steady_state(omega_m, dt=25e-6):
    """Speed held (J × 1e5): after 0.1 s, one 40-ms window (≥ 3.8 electrical periods) of mean values."""
    pars = PARS.deviated(J=1e5)
    model = PmsmModel(pars)
    model.reset(omega_m=omega_m)
    for _ in range(100):
        model.step_off(PULSE_INHIBIT, 0.0, 1e-3)
    n = int(round(40e-3 / dt))
    i_dc = p_cu = tau_e = peak = 0.0
    for _ in range(n):
        model.step_off(PULSE_INHIBIT, 0.0, dt)
        phases = model.phase_currents()
        i_dc += 0.5 * sum(abs(i) for i in phases) / n  # the diodes pass ½ Σ|i_x| into the DC link
        p_cu += 1.5 * pars.R_s * (model.i_d ** 2 + model.i_q ** 2) / n
        tau_e += model.tau_e / n
        peak = max(peak, max(abs(i) for i in phases))
    return model, i_dc, p_cu, tau_e, peak


def test_rectifier_conducts_just_above_the_onset():
    onset = rectifier_onset_speed(PARS)
    _, i_dc_below, _, _, _ = rectifier_steady_state(onset - 0.2)
    _, i_dc_above, _, _, peak = rectifier_steady_state(onset + 0.3)
    assert i_dc_below == 0.0
    assert 0.0 < peak < 0.01 and i_dc_above > 0.0


@pytest.mark.parametrize("omega_m, i_dc_expected", [(200.0, 0.08542), (220.0, 1.844), (235.0, 3.285)])
def test_rectifier_braking_power_goes_into_the_dc_link(omega_m, i_dc_expected):
    """−τ_e ω_m = u_dc ī_dc + P_Cu over whole periods (energy balance of the diodes into a stiff u_dc), the
    braking torque grows with speed and the currents stay below the trip up to the over-speed trip."""
    model, i_dc, p_cu, tau_e, peak = rectifier_steady_state(omega_m)
    p_mech = -tau_e * model.omega_m
    assert p_mech == pytest.approx(PARS.u_dc * i_dc + p_cu, rel=2e-3)
    assert i_dc == pytest.approx(i_dc_expected, rel=2e-3)
    assert tau_e < 0.0 and peak < PARS.i_trip


# ---- against a fine-step reference --------------------------------------------------------------------------


class DiodeBridgeReference:
    """The machine behind six ideal diodes into u_dc, written independently of plant_emulator in stator
    flux linkage ψ_αβ with L(θ) = L_s I + L_Δ [[cos 2θ, sin 2θ], [sin 2θ, −cos 2θ]]:

    - three phases conduct: ψ' = u − R i, i = L⁻¹ (ψ − ψ_f e^{jθ}), u = (2/3) Σ v_x x̂, v_x = −s_x u_dc/2;
    - two conduct (x, y), z blocked: i = ι w on w = (x̂ − ŷ)/√3 ⊥ ẑ; the state is the loop flux λ = w·ψ,
      λ' = w·u₀ − R ι, ι = (λ − ψ_f w·e^{jθ}) / (wᵀ L w); the blocked pole voltage
      v_z = 1.5 [(ẑ·ψ)' − ẑ·u₀] from the derivative of ẑ·ψ = ι ẑᵀ L w + ψ_f ẑ·e^{jθ};
    - none conducts: i = 0.
    τ_e = 1.5 n_p (ψ_α i_β − ψ_β i_α). Diode events are solve_ivp terminal events (DOP853, rtol 1e-11,
    max_step 10 µs); a turn-on restarts NUDGE_S past the located root so that the new mode starts on the
    conducting side.
    """

    NUDGE_S = 1e-9

    def __init__(self, pars):
        self.p = pars
        self.unit = [np.array([math.cos(a), math.sin(a)]) for a in (0.0, 2.0 * math.pi / 3.0, -2.0 * math.pi / 3.0)]

    def L(self, th):
        ls, ld = 0.5 * (self.p.L_d + self.p.L_q), 0.5 * (self.p.L_d - self.p.L_q)
        c2, s2 = math.cos(2 * th), math.sin(2 * th)
        return np.array([[ls + ld * c2, ld * s2], [ld * s2, ls - ld * c2]])

    def dL(self, th):
        ld = 0.5 * (self.p.L_d - self.p.L_q)
        c2, s2 = math.cos(2 * th), math.sin(2 * th)
        return 2.0 * ld * np.array([[-s2, c2], [c2, s2]])

    def pm(self, th):
        return self.p.psi_f * np.array([math.cos(th), math.sin(th)])

    def u0(self, s):
        return sum(-s[k] * self.p.u_dc / 3.0 * self.unit[k] for k in range(3) if s[k])

    def pair(self, s):
        x, y = [k for k in range(3) if s[k]]
        return 3 - x - y, (self.unit[x] - self.unit[y]) / math.sqrt(3.0)

    @staticmethod
    def n_on(s):
        return sum(1 for v in s if v)

    def current(self, s, y):
        """(i_αβ, ω_m, θ_e) of the ODE state y of mode s."""
        if self.n_on(s) == 3:
            return np.linalg.solve(self.L(y[3]), y[:2] - self.pm(y[3])), y[2], y[3]
        if self.n_on(s) == 2:
            lam, w_m, th = y
            w = self.pair(s)[1]
            return (lam - w @ self.pm(th)) / (w @ self.L(th) @ w) * w, w_m, th
        return np.zeros(2), y[0], y[1]

    def state(self, i_ab, w_m, th, s):
        """The ODE state of mode s for a current i_αβ, speed and angle."""
        psi = self.L(th) @ i_ab + self.pm(th)
        if self.n_on(s) == 3:
            return np.array([psi[0], psi[1], w_m, th])
        if self.n_on(s) == 2:
            return np.array([self.pair(s)[1] @ psi, w_m, th])
        return np.array([w_m, th])

    def rhs(self, t, y, s, tau_load):
        p = self.p
        i, w_m, th = self.current(s, y)
        psi = self.L(th) @ i + self.pm(th)
        d_w = (1.5 * p.n_p * (psi[0] * i[1] - psi[1] * i[0]) - p.B * w_m - tau_load) / p.J
        if self.n_on(s) == 3:
            d_psi = self.u0(s) - p.R_s * i
            return [d_psi[0], d_psi[1], d_w, p.n_p * w_m]
        if self.n_on(s) == 2:
            w = self.pair(s)[1]
            return [w @ self.u0(s) - p.R_s * (w @ i), d_w, p.n_p * w_m]
        return [d_w, p.n_p * w_m]

    def v_z(self, s, y, tau_load):
        p = self.p
        z, w = self.pair(s)
        zh = self.unit[z]
        i, w_m, th = self.current(s, y)
        iota = i @ w
        w_e = p.n_p * w_m
        d_pm = p.psi_f * w_e * np.array([-math.sin(th), math.cos(th)])
        d_iota = (self.rhs(0.0, y, s, tau_load)[0] - w @ d_pm - iota * w_e * (w @ self.dL(th) @ w)) / (
            w @ self.L(th) @ w)
        d_zpsi = d_iota * (zh @ self.L(th) @ w) + iota * w_e * (zh @ self.dL(th) @ w) + zh @ d_pm
        return 1.5 * (d_zpsi - zh @ self.u0(s))

    def back_emf(self, y):
        e = self.p.n_p * y[-2] * self.pm(y[-1])
        return [u @ np.array([-e[1], e[0]]) for u in self.unit]

    def events(self, s, tau_load):
        """(function, what): each function falls through zero at its event."""
        out = []
        for k in range(3):
            if s[k]:
                out.append((lambda t, y, *_, k=k: s[k] * (self.unit[k] @ self.current(s, y)[0]), ("off", k)))
        if self.n_on(s) == 2:
            half = 0.5 * self.p.u_dc
            out.append((lambda t, y, *_: half - self.v_z(s, y, tau_load), ("on", -1)))
            out.append((lambda t, y, *_: half + self.v_z(s, y, tau_load), ("on", 1)))
        if self.n_on(s) == 0:
            for a in range(3):
                for b in range(3):
                    if a != b:
                        out.append((lambda t, y, *_, a=a, b=b: self.p.u_dc - self.back_emf(y)[a] + self.back_emf(y)[b],
                                    ("line", a, b)))
        for f, _ in out:
            f.terminal, f.direction = True, -1
        return out

    def settle(self, s, y, tau_load):
        """A blocked phase whose voltage is already outside the band turns on."""
        if self.n_on(s) == 0:
            e = self.back_emf(y)
            hi, lo = int(np.argmax(e)), int(np.argmin(e))
            if e[hi] - e[lo] > self.p.u_dc:
                s2 = [0, 0, 0]
                s2[hi], s2[lo] = -1, 1
                return self.settle(s2, self.state(np.zeros(2), y[0], y[1], s2), tau_load)
        if self.n_on(s) == 2:
            v = self.v_z(s, y, tau_load)
            if abs(v) > 0.5 * self.p.u_dc:
                s2 = list(s)
                s2[self.pair(s)[0]] = -1 if v > 0 else 1
                return s2, self.state(*self.current(s, y), s2)
        return s, y

    def segment(self, t0, t1, y, s, tau_load, t_eval, out, events=None):
        sol = solve_ivp(self.rhs, (t0, t1), y, method="DOP853", rtol=1e-11, atol=1e-12, max_step=1e-5,
                        args=(s, tau_load), events=events, dense_output=True)
        assert sol.status >= 0, sol.message
        for tk in t_eval[(t_eval > t0) & (t_eval <= sol.t[-1])]:
            i, w_m, th = self.current(s, sol.sol(tk))
            c, sn = math.cos(th), math.sin(th)
            out.append((i[0] * c + i[1] * sn, -i[0] * sn + i[1] * c, w_m, th))
        return sol

    def run(self, i_d, i_q, omega_m, theta_e, tau_load, t_end, t_eval):
        """Rows (i_d, i_q, ω_m, θ_e) at t_eval, and the number of diode events."""
        c, sn = math.cos(theta_e), math.sin(theta_e)
        i_ab = np.array([i_d * c - i_q * sn, i_d * sn + i_q * c])
        s = [0 if abs(u @ i_ab) < 1e-12 else (1 if u @ i_ab > 0 else -1) for u in self.unit]
        s, y = self.settle(s, self.state(i_ab, omega_m, theta_e, s), tau_load)
        t, out, n_events = 0.0, [], 0
        while True:
            evs = self.events(s, tau_load)
            sol = self.segment(t, t_end, y, s, tau_load, t_eval, out, [f for f, _ in evs] or None)
            if sol.status == 0:
                return np.array(out), n_events
            hit = next(k for k in range(len(evs)) if len(sol.t_events[k]))
            t, y = sol.t_events[hit][0], sol.y_events[hit][0]
            what = evs[hit][1]
            s_new = list(s)
            if what[0] == "off":
                s_new[what[1]] = 0
                if self.n_on(s_new) == 1:
                    s_new = [0, 0, 0]
            else:
                if what[0] == "on":
                    s_new[self.pair(s)[0]] = what[1]
                else:
                    s_new[what[1]], s_new[what[2]] = -1, 1
                y = self.segment(t, t + self.NUDGE_S, y, s, tau_load, t_eval, out).y[:, -1]
                t += self.NUDGE_S
            s, y = self.settle(s_new, self.state(*self.current(s, y), s_new), tau_load)
            n_events += 1


#: (label, state at t = 0 (i_d, i_q, ω_m, θ_e), τ_load, sample period, duration)
REFERENCE_CASES = {
    "disable-80": ((-1.0, I_Q_RATED, 80.0, 0.3), PARS.tau_rated, 125e-6, 10e-3),
    "disable-185": ((-1.0, I_Q_RATED, 185.0, 1.3), PARS.tau_rated, 125e-6, 10e-3),
    "rectifier-222": ((0.0, 0.0, 222.0, 0.3), 0.0, 1e-3, 30e-3),
}


@functools.lru_cache(maxsize=None)
def reference_run(label):
    x0, tau_load, ts, duration = REFERENCE_CASES[label]
    n = int(round(duration / ts))
    return DiodeBridgeReference(PARS).run(*x0, tau_load, duration, ts * np.arange(1, n + 1))


def model_run(label, **model_kwargs):
    x0, tau_load, ts, duration = REFERENCE_CASES[label]
    model = PmsmModel(PARS, **model_kwargs)
    model.reset(*x0)
    out = []
    for _ in range(int(round(duration / ts))):
        model.step_off(PULSE_INHIBIT, tau_load, ts)
        out.append((model.i_d, model.i_q, model.omega_m, model.theta_e))
    return np.array(out)


def errors(x, ref):
    """Peak-normalised: max|i_dq − i_dq,ref| / max|i_dq,ref|, max|ω − ω_ref| / max|ω_ref|."""
    e_i = np.max(np.hypot(x[:, 0] - ref[:, 0], x[:, 1] - ref[:, 1])) / np.max(np.hypot(ref[:, 0], ref[:, 1]))
    return float(e_i), float(np.max(np.abs(x[:, 2] - ref[:, 2])) / np.max(np.abs(ref[:, 2])))


@pytest.mark.parametrize("label, bound, n_events", [("disable-80", 1e-7, 2), ("disable-185", 1e-6, 2),
                                                    ("rectifier-222", 5e-6, 38)])
def test_pulse_inhibit_matches_the_fine_step_reference(label, bound, n_events):
    """Default sub-steps (125 µs) within `bound`; half the sub-step at least 8× closer (RK4 order kept
    across the located diode events)."""
    ref, events = reference_run(label)
    assert events == n_events
    e_i, e_w = errors(model_run(label), ref)
    assert e_i < bound and e_w < bound
    e_i_half, _ = errors(model_run(label, h_max=62.5e-6), ref)
    assert e_i_half < e_i / 8.0


# ---- active short circuit -------------------------------------------------------------------------------


@pytest.mark.parametrize("omega_m, peak_expected", [(40.0, 9.81), (60.0, 14.15), (80.0, 17.37), (150.0, 22.72)])
def test_asc_is_the_zero_voltage_model_with_its_peak_currents(omega_m, peak_expected):
    """From zero current (issue 13): the short-circuit transient overshoots the 13.68-A trip from ≈ 60 rad/s."""
    model, peak, _, _ = disable(ASC, omega_m, 0.0, 0.0, 0.0, 0.0, 1e-4, 0.2)
    assert peak == pytest.approx(peak_expected, abs=0.01)
    zero_voltage = PmsmModel(PARS)
    zero_voltage.reset(omega_m=omega_m)
    for _ in range(2000):
        zero_voltage.step(0.0, 0.0, 0.0, 1e-4)
    assert (zero_voltage.i_d, zero_voltage.i_q, zero_voltage.omega_m) == (model.i_d, model.i_q, model.omega_m)


def test_asc_above_speed_switches_at_the_threshold():
    """ASC from the threshold up (the current of the short circuit flows), pulse inhibit below (none does)."""
    safe = SafeState("asc-above-speed", 100.0)
    fast, _, _, _ = disable(safe, 120.0, 0.0, 0.0, 0.0, 0.0, 1e-3, 5e-3)
    slow, _, t_zero, _ = disable(safe, 80.0, 0.0, 0.0, 0.0, 0.0, 1e-3, 5e-3)
    assert math.hypot(fast.i_d, fast.i_q) > 5.0
    assert slow.i_d == slow.i_q == 0.0 and t_zero == pytest.approx(1e-3)


def test_pulse_inhibit_after_asc_and_back_to_modulation():
    """The diode states are read from the currents: any inverter mode may precede or follow pulse inhibit."""
    model = PmsmModel(PARS)
    model.reset(omega_m=100.0)
    for _ in range(20):
        model.step_off(ASC, 0.0, 1e-3)
    assert math.hypot(model.i_d, model.i_q) > 10.0
    for _ in range(5):
        model.step_off(PULSE_INHIBIT, 0.0, 1e-3)
    assert model.i_d == model.i_q == 0.0
    model.step(50.0, 0.0, 0.0, 1e-3)
    assert model.i_d != 0.0
    model.step_off(PULSE_INHIBIT, 0.0, 1e-3)
    model.step_off(PULSE_INHIBIT, 0.0, 1e-3)
    assert model.i_d == model.i_q == 0.0


def test_step_off_rejects_a_bad_dt():
    with pytest.raises(ValueError, match="dt"):
        PmsmModel(PARS).step_off(PULSE_INHIBIT, 0.0, 0.0)


def test_non_finite_state_is_left_to_the_trip_check():
    model = PmsmModel(PARS)
    model.reset(i_d=float("nan"), omega_m=100.0)
    model.step_off(PULSE_INHIBIT, 0.0, 1e-3)
    assert model.trip() == "non_finite"
