"""Sensor models: what the controller measures of the machine, deterministic for a given seed.

Phase currents (two shunts/Hall sensors on phases a and b):

    i_x,meas = Q(i_x + offset_x + n_x),   n_x ~ N(0, current_noise_std²),   x ∈ {a, b}
    Q(i)     = current_lsb · round(i / current_lsb)   (ADC quantisation; no rounding when lsb = 0)

Rotor angle (incremental/absolute encoder with ``encoder_counts`` counts per mechanical revolution,
aligned so count 0 is θ_e = 0): the electrical angle is floored to the count,

    q_θ = 2π n_p / encoder_counts [electrical rad],   θ_e,meas = q_θ · floor(θ_e / q_θ)

(exact for counts divisible by n_p; otherwise the count grid differs slightly between pole pairs).
encoder_counts = 0 means an ideal angle sensor.

Speed, ``speed_source``:
- ``"model"``: ω_m,meas = ω_m + n_ω, n_ω ~ N(0, speed_noise_std²);
- ``"encoder"``: backward difference of the quantised angle over the simulated time Δt the model
  advanced since the previous sample (``model.t``): ω_m,meas = wrap(θ_e,meas,k − θ_e,meas,k−1) /
  (n_p Δt) + n_ω, resolution 2π/(encoder_counts Δt), valid while |Δθ_e| < π per sample. The first
  sample returns the true speed (the estimator primes itself); a repeated sample (Δt = 0) repeats
  the last estimate.

Noise draws use one ``random.Random(seed)``, in a fixed order, only for non-zero stds.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

from plant_emulator.model import PmsmModel

SPEED_SOURCES = ("model", "encoder")
_TAU = 2.0 * math.pi


@dataclass(frozen=True)
class SensorCfg:
    """[plant.sensors]: currents in A, speed noise in mechanical rad/s, encoder counts per mechanical rev."""

    current_noise_std: float = 0.0
    current_offset_a: float = 0.0
    current_offset_b: float = 0.0
    current_lsb: float = 0.0
    encoder_counts: int = 0
    speed_noise_std: float = 0.0
    speed_source: str = "model"

    def __post_init__(self) -> None:
        for name in ("current_noise_std", "current_lsb", "speed_noise_std"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        for name in ("current_offset_a", "current_offset_b"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        if self.encoder_counts < 0:
            raise ValueError(f"encoder_counts must be >= 0 (0 = ideal), got {self.encoder_counts!r}")
        if self.speed_source not in SPEED_SOURCES:
            raise ValueError(f"speed_source must be one of {', '.join(SPEED_SOURCES)}, got {self.speed_source!r}")
        if self.speed_source == "encoder" and self.encoder_counts == 0:
            raise ValueError("speed_source = 'encoder' needs encoder_counts > 0")


class SensorModel:
    """``measure(model) -> (i_a, i_b, theta_e, omega_m)`` as the controller sees them."""

    def __init__(self, cfg: SensorCfg, seed: int = 0) -> None:
        self.cfg = cfg
        self._rng = random.Random(seed)
        self._theta_prev: float | None = None
        self._t_prev = 0.0
        self._omega_prev = 0.0

    def reset(self, seed: int) -> None:
        """Restart the noise sequence and the speed estimator."""
        self._rng = random.Random(seed)
        self._theta_prev = None

    def measure(self, model: PmsmModel) -> tuple[float, float, float, float]:
        """Sample the machine: phase currents [A], electrical angle [rad], mechanical speed [rad/s]."""
        cfg = self.cfg
        gauss = self._rng.gauss
        i_a, i_b, _ = model.phase_currents()
        i_a += cfg.current_offset_a
        i_b += cfg.current_offset_b
        if cfg.current_noise_std:
            i_a += gauss(0.0, cfg.current_noise_std)
            i_b += gauss(0.0, cfg.current_noise_std)
        lsb = cfg.current_lsb
        if lsb:
            i_a = lsb * round(i_a / lsb)
            i_b = lsb * round(i_b / lsb)
        theta_e = model.theta_e
        n_p = model.pars.n_p
        if cfg.encoder_counts:
            q_theta = _TAU * n_p / cfg.encoder_counts
            theta_e = q_theta * math.floor(theta_e / q_theta)
        if cfg.speed_source == "encoder":
            omega_m = self._encoder_speed(theta_e, n_p, model.t, model.omega_m)
        else:
            omega_m = model.omega_m
        if cfg.speed_noise_std:
            omega_m += gauss(0.0, cfg.speed_noise_std)
        return i_a, i_b, theta_e, omega_m

    def _encoder_speed(self, theta_e: float, n_p: int, t: float, omega_m_true: float) -> float:
        """wrap(θ_e,k − θ_e,k−1) / (n_p (t_k − t_k−1)) over the quantised angle."""
        previous = self._theta_prev
        dt = t - self._t_prev
        if previous is None:
            omega_m = omega_m_true
        elif dt > 0.0:
            omega_m = math.remainder(theta_e - previous, _TAU) / (n_p * dt)
        else:
            return self._omega_prev
        self._theta_prev = theta_e
        self._t_prev = t
        self._omega_prev = omega_m
        return omega_m
