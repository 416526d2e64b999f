"""Deterministic fake controller signals for the telemetry tests: every value is a known function of k."""

from __future__ import annotations

import math

from controllers.signals import attribute_reader
from hil.telemetry import signals as sig

TS = 1e-3
W_1 = 1.0
U_MAX = 540.0 / math.sqrt(3.0)


class FakeSignals:
    """Stands in for a controller's `signals` object (the attribute names of the FOC contract)."""

    snapshot = attribute_reader([s.name for s in sig.CONTROLLER + sig.OBSERVER])

    def __init__(self) -> None:
        for s in sig.CONTROLLER + sig.OBSERVER:
            setattr(self, s.name, 0.0)

    def update(self, k: int) -> None:
        t = k * TS
        self.omega_m_ref = 100.0 * (1.0 - math.exp(-t / 0.05))
        self.omega_m = self.omega_m_ref + 2.0 * math.exp(-t / 0.1) * math.sin(40.0 * t)
        self.omega_m_meas = self.omega_m + 0.1 * math.sin(900.0 * t)
        self.eta_1 = self.omega_m - self.omega_m_ref
        self.eta_2 = 0.01 * math.cos(30.0 * t)
        self.i_d = 0.001 * k % 0.5
        self.i_q = 5.0 * math.exp(-t)
        self.i_d_ref = 0.0
        self.i_q_ref = self.i_q + self.eta_2
        self.alpha_hat_1 = self.i_q_ref + 0.1 * math.sin(20.0 * t)
        self.e_1 = self.alpha_hat_1 - self.i_q_ref
        self.w_1 = W_1
        self.theta_hat_1 = 1e-4 * k
        self.theta_hat_2 = 2e-4 * k
        self.epsilon = 1.0 / (t * t + 1.0)
        self.u_d = -20.0 * math.sin(t)
        self.u_q = 300.0 * math.sin(3.0 * t)
        self.u_abs = math.hypot(self.u_d, self.u_q)
        self.u_max = U_MAX
        self.sat_voltage = 1.0 if self.u_abs >= 299.0 else 0.0
        self.sat_current = 1.0 if k % 1000 < 10 else 0.0
        self.d_hat_1 = 50.0 * math.sin(2.0 * t)
        self.d_hat_2 = -3.0 * math.cos(2.0 * t)


def expected_row(name: str, k: int, fake: FakeSignals) -> float:
    """The value of signal `name` at tick k, for CONTROLLER, OBSERVER and DERIVED names."""
    fake.update(k)
    return -fake.w_1 if name == "-w_1" else getattr(fake, name)


def loop_row(k: int) -> tuple[float, float, float]:
    return (1e-6 * (k % 97), 2e-5 + 1e-7 * (k % 13), float(k // 2500))


def bus_row(k: int) -> tuple[float, ...]:
    return (float(k), float(k), float(k // 4000), float(k // 3000), 0.25 + 0.01 * (k % 5))


def plant_row(k: int) -> tuple[float, ...]:
    t = k * TS
    omega = 100.0 * (1.0 - math.exp(-t / 0.05))
    return omega, 0.0, 5.0 * math.exp(-t), 14.0 if t >= 1.0 else 0.0, 1.5 * t, omega  # ω_L = ω_m: a rigid shaft
