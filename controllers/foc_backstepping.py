"""PMSM speed control by command-filtered adaptive backstepping (control-law.md §4), sampled.

Per step, with measured i_d, i_q (Clarke → Park), θ_e, ω_m and t_k = k T:

  ω      = ωhat_m of the speed estimator (controllers/speed_estimator.py) if `speed_estimator`,
           else the measured ω_m;   ω_e = n_p ω
  ε_i    = max(o / (t_k² + λ), floor_i),   floor_1 = eps_floor_1 (speed layer), floor_2 = eps_floor
  η_1    = ω − ω_ref,     g_1 = 1.5 n_p ((L_d − L_q) i_d + ψ_f)/J,   f_1 = −(B/J) ω + dhat_1
  α_1    = (−k_1 η_1 − k_n η_1³/(η_1² + δ²) − f_1 + ω_ref' − θhat_1 η_1/√(η_1²+ε_1²))/g_1
           − η_1 d_1²/√(η_1² d_1²+ε_1²)
           k_n = `nonlinear_damping`: nonlinear damping, slope 0 at η_1 = 0 and k_n for |η_1| ≫ δ, so
           the speed layer is soft inside the speed estimate's noise and stiff outside it (it adds
           −k_n η_1⁴/(η_1² + δ²) ≤ 0 to the Lyapunov derivative); the quiet band
           δ = quiet_band_per_resolution · ρ with ρ the speed resolution the estimator measures
           (≈ 1.5 × one angle count per sample: 4.6 rad/s for 2048 counts, 1.1 for 8192), 0 while
           ρ < `exact_resolution` (an exact angle: k_n then acts at every η_1), `quiet_band` without
           the estimator
  i_q*   = clamp(α_1, ±i_max)                                   (sat_current)
  αhat_1, αhat_1' = command filter (backward Euler, |e_1| < w_1) of i_q*
  η_2    = i_q − αhat_1
  f_2    = −(R_s/L_q) i_q − n_p (L_d/L_q) ω i_d^c − n_p ψ_f ω/L_q + dhat_2
  u_q    = L_q (−k_2 η_2 − f_2 + αhat_1' − c g_1 (η_1 − ζ_1) − θhat_2 η_2/√(η_2²+ε_2²)),
           c = `cross_term_weight` (the Lyapunov function ½η_1² + η_2²/(2c); c = 1 is the paper's)
  ζ_1   += T (−k ζ_1 + g_1 (i_q* − α_1)),  k = k_1 + k_n η_1²/(η_1² + δ²) the damping of this tick
           (if `saturation_compensation`; ζ_1 = 0 while the current limit is not active, so the law
           is unchanged there)
  u_d    = PI_d(i_d* − i_d) − ω_e L_q i_q^c   (if `decoupling`),  i_d* = 0
           the cross-coupling currents i^c = κ i + (1 − κ) i* blend the measured currents and
           their references (i_q* here: αhat_1), κ = `decoupling_feedback` (1: measured, as before;
           the measured coupling closes a loop through the delay that one extra sample of it
           destabilises above ω_e ≈ 300 rad/s)
  |u_dq| ≤ u_dc/√3, d axis first (sat_voltage), PI back-calculation from the limited u_d
  θhat_i += T (η_i²/(r_i √(η_i²+ε_i²)) − σ θhat_i), the first term frozen while |η_1| < dead_zone,
            with the estimator while |η_1| < max(dead_zone, δ) (a dead zone scaled to the sensor's
            resolution), or while either limit is active, and
            θhat_i ≤ theta_max_i (σ-modification with projection)
  dhat_1 : the speed estimator's disturbance estimate if `speed_estimator`, else a disturbance
           observer on the measured ω_m driven by g_1 i_q + f_1 (if `observer`)
  dhat_2 : current-layer disturbance observer on i_q driven by u_q/L_q + f_2, with u_q the
           limited command that is applied over the next interval, i.e. the one computed
           `delay_samples` ticks ago (if `current_observer`)
  u_αβ   = inverse Park of the limited u_dq at θ_e + a ω_e T, a = delay_samples + ½ + advance_margin · fade(|ω|)
           (if `delay_compensation`; delay_samples + ½: the angle the rotor has mid-way through
           application; the margin hedges one unknown extra sample and fades out towards the
           voltage-limit speed, controllers/foc_common.advance_samples)

With the speed estimator, both observers and σ off, c = 1, κ = 1, no advance margin and floor_1 = floor_2
this is the paper's law with the sampled-implementation additions only (preset
"backstepping-paper", hil/config/controllers.py).  ζ_1 is the compensating signal of
command-filtered backstepping for the clamped part of α_1: while the current limit holds i_q*
below α_1, the cross term (which exists to cancel g_1 η_1 η_2 in the Lyapunov derivative) would
otherwise push i_q past the limit in proportion to the speed error the limit itself causes, and
trip the drive on over-current.  Gains and the reasons for their defaults: docs/controller.md.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from controllers.command_filter import CommandFilter, CommandFilterPars
from controllers.foc_common import FocMachine, advance_samples, check_finite, output_stage
from controllers.gains import (GainError, require_below_sample_rate, require_fraction, require_non_negative,
                               require_positive)
from controllers.observer import DisturbanceObserver
from controllers.pi import PiController, PiPars
from controllers.signals import FocSignals
from controllers.speed_estimator import speed_estimator_for
from controllers.smoothing import adaptation_rate, filter_compensation, paper_epsilon, robust_term
from controllers.transforms import clarke, park


@dataclass(frozen=True)
class BacksteppingFocGains:
    """Gains of `BacksteppingFoc` ([controller.backstepping] in a scenario); units in docs/controller.md."""

    k1: float = 10.0
    nonlinear_damping: float = 80.0
    quiet_band: float = 0.3
    quiet_band_per_resolution: float = 0.1
    exact_resolution: float = 0.3
    k2: float = 250.0
    w1: float = 2.0
    d1: float = 2.0
    xi1: float = 400.0
    r1: float = 1.0
    r2: float = 1.0
    o: float = 1.0
    lam: float = 1.0
    eps_floor: float = 0.5
    eps_floor_1: float = 80.0
    cross_term_weight: float = 0.1
    dead_zone: float = 0.2
    theta_max_1: float = 50.0
    theta_max_2: float = 50.0
    sigma: float = 1.0
    current_bandwidth: float = 250.0
    decoupling: bool = True
    decoupling_feedback: float = 0.4
    delay_compensation: bool = True
    delay_samples: int = 1
    advance_margin: float = 0.75
    speed_estimator: bool = True
    estimator_bandwidth: float = 150.0
    estimator_disturbance_ratio: float = 1.0
    observer: bool = True
    observer_bandwidth: float = 60.0
    current_observer: bool = True
    current_observer_bandwidth: float = 200.0
    saturation_compensation: bool = True

    def __post_init__(self) -> None:
        require_positive(self, "k1", "quiet_band", "k2", "w1", "d1", "xi1", "r1", "r2", "o", "lam", "current_bandwidth",
                         "observer_bandwidth", "current_observer_bandwidth", "cross_term_weight",
                         "estimator_bandwidth", "estimator_disturbance_ratio")
        require_non_negative(self, "nonlinear_damping", "quiet_band_per_resolution", "exact_resolution", "eps_floor", "eps_floor_1", "dead_zone", "theta_max_1", "theta_max_2",
                             "sigma", "delay_samples", "advance_margin")
        require_fraction(self, "decoupling_feedback")
        if self.d1 < self.w1:
            raise GainError("d1", f"the law needs d1 >= w1 = {self.w1}, got {self.d1}")
        if self.cross_term_weight > 1.0:
            raise GainError("cross_term_weight", f"must be in (0, 1] (1: the paper's law), got {self.cross_term_weight}")

    def check_sample_period(self, ts: float) -> None:
        """Loops that a controller sampled at ts with one sample of delay cannot carry raise GainError."""
        require_below_sample_rate(self, ts, "k2", "current_bandwidth", "observer_bandwidth",
                                  "current_observer_bandwidth", "estimator_bandwidth", "sigma")


class BacksteppingFoc:
    """step(i_a, i_b, θ_e, ω_m, ω_ref, ω_ref', T) → (u_α, u_β); `signals` holds the internals."""

    #: the controller API this class implements (controllers/api.py, docs/plugins.md)
    API_VERSION = 1
    gains_cls = BacksteppingFocGains

    def __init__(self, nominal, gains: BacksteppingFocGains = BacksteppingFocGains()) -> None:
        machine = FocMachine.from_pmsm(nominal)
        self.machine = machine
        self.gains = gains
        self.signals = FocSignals()
        self.filter = CommandFilter(CommandFilterPars(w=gains.w1, xi=gains.xi1))
        self.pi_d = PiController(PiPars(kp=gains.current_bandwidth * machine.L_d,
                                        ki=gains.current_bandwidth * machine.R_s))
        self._B_J = machine.B / machine.J
        self.estimator = speed_estimator_for(gains, machine.n_p, self._B_J)
        self.observer = (DisturbanceObserver(gains.observer_bandwidth)
                         if gains.observer and not gains.speed_estimator else None)
        self.current_observer = (DisturbanceObserver(gains.current_observer_bandwidth)
                                 if gains.current_observer else None)
        self._kt_J = machine.kt_J
        self._kr_J = machine.kr_J
        self._R_Lq = machine.R_s / machine.L_q
        self._pLd_Lq = machine.n_p * machine.L_d / machine.L_q
        self._ppsi_Lq = machine.n_p * machine.psi_f / machine.L_q
        self._advance = gains.delay_samples + 0.5 if gains.delay_compensation else 0.0
        self._advance_margin = gains.advance_margin if gains.delay_compensation else 0.0
        self._omega_m_voltage_limit = machine.omega_m_voltage_limit
        self._decoupling = 1.0 if gains.decoupling else 0.0
        self._kappa = gains.decoupling_feedback
        self._d_hat_1_gain = 1.0 if gains.observer else 0.0
        self.reset()

    def reset(self) -> None:
        """Back to t = 0: θhat = 0, integrators cleared, αhat_1 re-initialised at the next step."""
        self.t = 0.0
        self.theta_hat_1 = 0.0
        self.theta_hat_2 = 0.0
        self.pi_d.reset()
        for part in (self.estimator, self.observer, self.current_observer):
            if part is not None:
                part.reset()
        #: limited u_q of the last delay_samples + 1 ticks, newest first
        self._u_q_history = deque([0.0] * (self.gains.delay_samples + 1), maxlen=self.gains.delay_samples + 1)
        self._started = False
        self.zeta_1 = 0.0
        self.signals.clear()
        self.signals.w_1 = self.gains.w1
        self.signals.u_max = self.machine.u_max
        self.signals.i_d_ref = 0.0

    def step(self, i_a: float, i_b: float, theta_e: float, omega_m: float,
             omega_m_ref: float, omega_m_ref_dot: float, dt: float) -> tuple[float, float]:
        gains = self.gains
        machine = self.machine
        i_d, i_q = park(*clarke(i_a, i_b), theta_e)
        g_1 = self._kt_J + self._kr_J * i_d
        omega_m_meas = omega_m
        estimator = self.estimator
        if estimator is not None:
            omega_m = estimator.update(theta_e, omega_m, i_q, g_1, dt)[1]
            d_hat_1 = estimator.d_hat
        omega_e = machine.n_p * omega_m
        t = self.t
        eps_t = paper_epsilon(t, gains.o, gains.lam)  # once, under each layer's floor
        eps_1 = max(eps_t, gains.eps_floor_1)
        eps_2 = max(eps_t, gains.eps_floor)
        theta_1 = self.theta_hat_1
        theta_2 = self.theta_hat_2
        observer = self.observer
        if estimator is None:
            d_hat_1 = observer.d_hat if observer is not None else 0.0
        current_observer = self.current_observer
        d_hat_2 = current_observer.d_hat if current_observer is not None else 0.0

        f_1 = self._d_hat_1_gain * d_hat_1 - self._B_J * omega_m
        eta_1 = omega_m - omega_m_ref
        if estimator is None:
            quiet_band = gains.quiet_band
        else:
            resolution = estimator.speed_resolution
            quiet_band = gains.quiet_band_per_resolution * resolution if resolution >= gains.exact_resolution else 0.0
        eta_1_sq = eta_1 * eta_1
        outside = eta_1_sq / (eta_1_sq + quiet_band * quiet_band) if quiet_band > 0.0 else 1.0
        damping = gains.k1 + gains.nonlinear_damping * outside
        alpha_1 = ((-damping * eta_1 - f_1 + omega_m_ref_dot - robust_term(theta_1, eta_1, eps_1)) / g_1
                   - filter_compensation(eta_1, gains.d1, eps_1))
        i_q_limit = machine.i_max
        sat_current = abs(alpha_1) > i_q_limit
        i_q_ref = math.copysign(i_q_limit, alpha_1) if sat_current else alpha_1
        if self._started:
            alpha_hat_1, alpha_hat_1_dot = self.filter.step(i_q_ref, dt)
        else:
            self.filter.reset(i_q_ref)
            alpha_hat_1, alpha_hat_1_dot = i_q_ref, 0.0
            self._started = True

        eta_2 = i_q - alpha_hat_1
        kappa = self._kappa
        f_2_model = -self._R_Lq * i_q - (self._pLd_Lq * kappa * i_d + self._ppsi_Lq) * omega_m
        zeta_1 = self.zeta_1
        u_q = machine.L_q * (-gains.k2 * eta_2 - f_2_model - d_hat_2 + alpha_hat_1_dot
                             - gains.cross_term_weight * g_1 * (eta_1 - zeta_1)
                             - robust_term(theta_2, eta_2, eps_2))
        error_d = -i_d
        u_d_pi = self.pi_d.output(error_d)
        i_q_coupling = alpha_hat_1 + kappa * (i_q - alpha_hat_1) if kappa != 1.0 else i_q
        u_d = u_d_pi - self._decoupling * omega_e * machine.L_q * i_q_coupling
        u_alpha, u_beta, u_d_lim, u_q_lim, sat_voltage = output_stage(
            u_d, u_q, theta_e, omega_e, dt, machine.u_max,
            advance_samples(self._advance, self._advance_margin, omega_m, self._omega_m_voltage_limit))
        self.pi_d.update(error_d, u_d, u_d_lim, dt)

        adaptation_band = gains.dead_zone if estimator is None else max(gains.dead_zone, quiet_band)
        frozen = sat_voltage or sat_current or abs(eta_1) < adaptation_band
        sigma = gains.sigma
        rate_1 = 0.0 if frozen else adaptation_rate(eta_1, gains.r1, eps_1)
        rate_2 = 0.0 if frozen else adaptation_rate(eta_2, gains.r2, eps_2)
        self.theta_hat_1 = min(theta_1 + dt * (rate_1 - sigma * theta_1), gains.theta_max_1)
        self.theta_hat_2 = min(theta_2 + dt * (rate_2 - sigma * theta_2), gains.theta_max_2)
        if observer is not None:
            observer.update(omega_m, g_1 * i_q - self._B_J * omega_m, dt)
        history = self._u_q_history
        history.appendleft(u_q_lim)
        if current_observer is not None:
            current_observer.update(i_q, history[-1] / machine.L_q + f_2_model, dt)
        if gains.saturation_compensation:
            self.zeta_1 = zeta_1 + dt * (-damping * zeta_1 + g_1 * (i_q_ref - alpha_1))
        self.t = t + dt

        if not math.isfinite(u_alpha + u_beta + self.theta_hat_1 + self.theta_hat_2
                             + self.pi_d.integral + alpha_hat_1 + alpha_hat_1_dot + d_hat_1 + d_hat_2):
            check_finite({"u_alpha": u_alpha, "u_beta": u_beta, "theta_hat_1": self.theta_hat_1,
                          "theta_hat_2": self.theta_hat_2, "pi_d.integral": self.pi_d.integral,
                          "alpha_hat_1": alpha_hat_1, "alpha_hat_1_dot": alpha_hat_1_dot,
                          "d_hat_1": d_hat_1, "d_hat_2": d_hat_2})

        s = self.signals
        s.write_loop(omega_m_ref, omega_m, omega_m_meas, eta_1, eta_2, i_d, i_q, i_q_ref, u_d_lim, u_q_lim,
                     sat_voltage, sat_current)
        s.alpha_hat_1 = alpha_hat_1
        s.e_1 = self.filter.e
        s.theta_hat_1 = theta_1
        s.theta_hat_2 = theta_2
        s.epsilon = eps_1
        s.d_hat_1 = d_hat_1 if (observer is not None or estimator is not None) else math.nan
        s.d_hat_2 = d_hat_2 if current_observer is not None else math.nan
        return u_alpha, u_beta
