"""Speed PI with active damping over internal-model current PIs (Harnefors, Control of Variable-Speed
Drives, 2002, §3.4, §5.4), written against pmsm-bench's controller API only (controllers.api).

Per step, with i_d, i_q = Park(Clarke(i_a, i_b), θ_e), ω = ω_m (measured), ω_e = n_p ω,
g_1 = 1.5 n_p ψ_f / J (nominal torque-to-acceleration gain [rad/s² per A]), e = ω_ref − ω:

  i_q* = clamp(k_p e + I_ω − b_a ω, ±i_max)      k_p = α_s/g_1, k_i = α_s²/g_1, b_a = (α_s − B/J)/g_1
  u_d  = K_p,d (0 − i_d)  + I_d − ω_e L_q i_q     K_p = α_c L, K_i = α_c R_s (IMC: the PI zero cancels R/L)
  u_q  = K_p,q (i_q* − i_q) + I_q + ω_e (L_d i_d + ψ_f)
  |u_dq| ≤ u_dc/√3 (d axis first), then inverse Park at θ_e + (D + ½) ω_e T (D samples of delay)

Active damping b_a places the inner mechanical pole at −α_s, so with the PI the speed loop is
ω/ω_ref = α_s/(s + α_s): no overshoot, and a load step decays as t·e^(−α_s t).  Every integrator
back-calculates from its limited output: I += T (k_i e + (k_i/k_p)(y_limited − y)).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from controllers.api import (API_VERSION, FocMachine, FocSignals, GainError, clarke, inverse_park,
                             limit_voltage_d_first, park, require_below_sample_rate, require_non_negative,
                             require_positive)


@dataclass(frozen=True)
class ActiveDampingPiGains:
    """[controller.active_damping_pi]: bandwidths [rad/s] and the modelled delay [samples]."""

    speed_bandwidth: float = field(default=40.0, metadata={"tune": (10.0, 100.0, "log")})
    current_bandwidth: float = field(default=300.0, metadata={"tune": (100.0, 450.0, "log")})
    delay_samples: int = 1

    def __post_init__(self) -> None:
        require_positive(self, "speed_bandwidth", "current_bandwidth")
        require_non_negative(self, "delay_samples")
        if self.speed_bandwidth * 4.0 > self.current_bandwidth:
            raise GainError("speed_bandwidth", f"must be at most current_bandwidth / 4 = {self.current_bandwidth / 4:g} "
                                               f"rad/s (bandwidth separation), got {self.speed_bandwidth}")

    def check_sample_period(self, ts: float) -> None:
        require_below_sample_rate(self, ts, "current_bandwidth")


class ActiveDampingPi:
    """The plug-in class: API_VERSION, gains_cls, (nominal, gains), reset(), step(...) → (u_α, u_β), signals."""

    API_VERSION = API_VERSION
    gains_cls = ActiveDampingPiGains

    def __init__(self, nominal, gains: ActiveDampingPiGains = ActiveDampingPiGains()) -> None:
        m = FocMachine.from_pmsm(nominal)
        self.machine = m
        self.signals = FocSignals()
        g_1 = m.kt_J
        a_s, a_c = gains.speed_bandwidth, gains.current_bandwidth
        self._kp_w, self._ki_w = a_s / g_1, a_s * a_s / g_1
        self._b_a = (a_s - m.B / m.J) / g_1
        self._kp_d, self._kp_q, self._ki_c = a_c * m.L_d, a_c * m.L_q, a_c * m.R_s
        self._advance = gains.delay_samples + 0.5
        self.reset()

    def reset(self) -> None:
        self._i_w = self._i_d = self._i_q = 0.0
        self.signals.clear()
        self.signals.u_max = self.machine.u_max
        self.signals.i_d_ref = 0.0

    def step(self, i_a: float, i_b: float, theta_e: float, omega_m: float,
             omega_m_ref: float, omega_m_ref_dot: float, dt: float) -> tuple[float, float]:
        m = self.machine
        i_d, i_q = park(*clarke(i_a, i_b), theta_e)
        omega_e = m.n_p * omega_m

        e_w = omega_m_ref - omega_m
        i_q_raw = self._kp_w * e_w + self._i_w - self._b_a * omega_m
        i_q_ref = max(-m.i_max, min(m.i_max, i_q_raw))
        self._i_w += dt * (self._ki_w * e_w + (self._ki_w / self._kp_w) * (i_q_ref - i_q_raw))

        e_d, e_q = -i_d, i_q_ref - i_q
        u_d_raw = self._kp_d * e_d + self._i_d - omega_e * m.L_q * i_q
        u_q_raw = self._kp_q * e_q + self._i_q + omega_e * (m.L_d * i_d + m.psi_f)
        u_d, u_q, sat_voltage = limit_voltage_d_first(u_d_raw, u_q_raw, m.u_max)
        self._i_d += dt * self._ki_c * (e_d + (u_d - u_d_raw) / self._kp_d)
        self._i_q += dt * self._ki_c * (e_q + (u_q - u_q_raw) / self._kp_q)

        self.signals.write_loop(omega_m_ref, omega_m, omega_m, -e_w, -e_q, i_d, i_q, i_q_ref, u_d, u_q,
                                sat_voltage, i_q_ref != i_q_raw)
        return inverse_park(u_d, u_q, theta_e + self._advance * omega_e * dt)
