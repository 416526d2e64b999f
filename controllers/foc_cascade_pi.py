"""Cascaded-PI field-oriented speed control: the conventional baseline on the FOC interface.

Per step, with measured i_d, i_q (Clarke → Park), θ_e, ω_m, g_1 = 1.5 n_p ψ_f / J (nominal
torque-to-acceleration gain); ω = ωhat_m of the speed estimator (controllers/speed_estimator.py)
if `speed_estimator`, else the measured ω_m; ω_e = n_p ω:

  i_q* = clamp(PI_ω(ω_ref − ω) + (ω_ref' + (B/J) ω)/g_1, ±i_max)   (feed-forward optional)
  u_d  = PI_d(0 − i_d) − ω_e L_q i_q^c                    (decoupling optional)
  u_q  = PI_q(i_q* − i_q) + ω_e (L_d i_d^c + ψ_f)        (decoupling optional)
         with i^c = κ i + (1 − κ) i*: the cross-coupling computed from the measured currents i
         (κ = `decoupling_feedback` = 1) or from the references i* (κ = 0), or a blend
  |u_dq| ≤ u_dc/√3 (d axis first), then inverse Park at θ_e + a ω_e T,
  a = delay_samples + ½ + advance_margin · fade(|ω|) (delay compensation, controllers/foc_common.advance_samples)

Each PI back-calculates from its limited output (controllers/pi.py).  Gains by
bandwidth (internal model / pole placement on the nominal machine):
current PIs k_p = α_c L, k_i = α_c R_s (the PI zero cancels the R/L pole, loop
bandwidth α_c); speed PI k_p = 2 α_s / g_1, k_i = α_s² / g_1 (a double closed-loop
pole at −α_s for ω' = g_1 i_q).  Decoupling from the measured currents closes a loop through
the delay: with one unknown extra sample of delay it is unstable above ω_e ≈ 300 rad/s
(100 rad/s mechanical); κ < 1 and an advance margin of half a sample keep the loop stable for
either (docs/controller.md §4.5).  The defaults are the tuning rule of docs/controller.md §7:
α_c = 250 rad/s (α_c T = 0.25), α_s = α_c / 5, the speed estimate at 150 rad/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.foc_common import FocMachine, advance_samples, check_finite, output_stage
from controllers.gains import (GainError, require_below_sample_rate, require_fraction, require_non_negative,
                               require_positive)
from controllers.pi import PiController, PiPars
from controllers.signals import FocSignals
from controllers.speed_estimator import speed_estimator_for
from controllers.transforms import clarke, park


@dataclass(frozen=True)
class CascadePiGains:
    """[controller.cascade_pi]: bandwidths [rad/s] and switches."""

    speed_bandwidth: float = 50.0
    current_bandwidth: float = 250.0
    feedforward: bool = True
    decoupling: bool = True
    decoupling_feedback: float = 0.4
    delay_compensation: bool = True
    delay_samples: int = 1
    advance_margin: float = 0.5
    speed_estimator: bool = True
    estimator_bandwidth: float = 150.0
    estimator_disturbance_ratio: float = 1.0

    def __post_init__(self) -> None:
        require_positive(self, "speed_bandwidth", "current_bandwidth", "estimator_bandwidth",
                         "estimator_disturbance_ratio")
        require_non_negative(self, "delay_samples", "advance_margin")
        require_fraction(self, "decoupling_feedback")
        if self.speed_bandwidth >= self.current_bandwidth:
            raise GainError("speed_bandwidth", f"must be below current_bandwidth = {self.current_bandwidth} rad/s, "
                                               f"got {self.speed_bandwidth}")

    def check_sample_period(self, ts: float) -> None:
        require_below_sample_rate(self, ts, "current_bandwidth", "estimator_bandwidth")


class CascadePiFoc:
    """step(i_a, i_b, θ_e, ω_m, ω_ref, ω_ref', T) → (u_α, u_β); `signals` as for BacksteppingFoc."""

    #: the controller API this class implements (controllers/api.py, docs/plugins.md)
    API_VERSION = 1
    gains_cls = CascadePiGains

    def __init__(self, nominal, gains: CascadePiGains = CascadePiGains()) -> None:
        machine = FocMachine.from_pmsm(nominal)
        self.machine = machine
        self.gains = gains
        self.signals = FocSignals()
        g_1 = machine.kt_J
        self._inv_g_1 = 1.0 / g_1
        self._B_J = machine.B / machine.J
        self._g_1 = g_1
        self.estimator = speed_estimator_for(gains, machine.n_p, self._B_J)
        a_s = gains.speed_bandwidth
        a_c = gains.current_bandwidth
        self.pi_speed = PiController(PiPars(kp=2.0 * a_s / g_1, ki=a_s * a_s / g_1))
        self.pi_d = PiController(PiPars(kp=a_c * machine.L_d, ki=a_c * machine.R_s))
        self.pi_q = PiController(PiPars(kp=a_c * machine.L_q, ki=a_c * machine.R_s))
        self._feedforward = 1.0 if gains.feedforward else 0.0
        self._decoupling = 1.0 if gains.decoupling else 0.0
        self._kappa = gains.decoupling_feedback
        self._advance = gains.delay_samples + 0.5 if gains.delay_compensation else 0.0
        self._advance_margin = gains.advance_margin if gains.delay_compensation else 0.0
        self._omega_m_voltage_limit = machine.omega_m_voltage_limit
        self.reset()

    def reset(self) -> None:
        for part in (self.pi_speed, self.pi_d, self.pi_q, self.estimator):
            if part is not None:
                part.reset()
        self.signals.clear()
        self.signals.u_max = self.machine.u_max
        self.signals.i_d_ref = 0.0

    def step(self, i_a: float, i_b: float, theta_e: float, omega_m: float,
             omega_m_ref: float, omega_m_ref_dot: float, dt: float) -> tuple[float, float]:
        machine = self.machine
        i_d, i_q = park(*clarke(i_a, i_b), theta_e)
        omega_m_meas = omega_m
        estimator = self.estimator
        if estimator is not None:
            omega_m = estimator.update(theta_e, omega_m, i_q, self._g_1, dt)[1]
        omega_e = machine.n_p * omega_m

        error_speed = omega_m_ref - omega_m
        i_q_unlimited = (self.pi_speed.output(error_speed)
                         + self._feedforward * (omega_m_ref_dot + self._B_J * omega_m) * self._inv_g_1)
        i_q_limit = machine.i_max
        sat_current = abs(i_q_unlimited) > i_q_limit
        i_q_ref = math.copysign(i_q_limit, i_q_unlimited) if sat_current else i_q_unlimited
        self.pi_speed.update(error_speed, i_q_unlimited, i_q_ref, dt)

        error_d = -i_d
        error_q = i_q_ref - i_q
        decoupling = self._decoupling * omega_e
        kappa = self._kappa
        i_q_coupling = i_q_ref + kappa * (i_q - i_q_ref) if kappa != 1.0 else i_q
        u_d = self.pi_d.output(error_d) - decoupling * machine.L_q * i_q_coupling
        u_q = self.pi_q.output(error_q) + decoupling * (machine.L_d * kappa * i_d + machine.psi_f)
        u_alpha, u_beta, u_d_lim, u_q_lim, sat_voltage = output_stage(
            u_d, u_q, theta_e, omega_e, dt, machine.u_max,
            advance_samples(self._advance, self._advance_margin, omega_m, self._omega_m_voltage_limit))
        self.pi_d.update(error_d, u_d, u_d_lim, dt)
        self.pi_q.update(error_q, u_q, u_q_lim, dt)

        if not math.isfinite(u_alpha + u_beta + self.pi_speed.integral + self.pi_d.integral + self.pi_q.integral):
            check_finite({"u_alpha": u_alpha, "u_beta": u_beta, "pi_speed.integral": self.pi_speed.integral,
                          "pi_d.integral": self.pi_d.integral, "pi_q.integral": self.pi_q.integral})

        self.signals.write_loop(omega_m_ref, omega_m, omega_m_meas, -error_speed, -error_q, i_d, i_q, i_q_ref,
                                u_d_lim, u_q_lim, sat_voltage, sat_current)
        return u_alpha, u_beta
