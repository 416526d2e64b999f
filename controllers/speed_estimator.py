"""Rotor speed and angle from the measured angle: a model-based tracking observer with torque feed-forward.

Why: the bench's speed measurement may be the backward difference of a quantised encoder angle
(a 2048-count encoder at 1 kHz moves in 3.07 rad/s steps) or a noisy tachometer; fed straight into
a high-gain speed law that turns into tens of volts of u_q chatter (docs/controller.md §4).  A drive
derives speed from the angle through an observer (ODrive: a PLL at 8 kHz; VESC: a PLL at the FOC
rate; InstaSPIN: an observer).  This one runs at the controller's rate and uses the mechanical
model, so the known electrical torque does not have to be "discovered" by the observer:

    θ_e' = n_p ω_m,     ω_m' = a + d,     d' = 0,     a = g_1(i_d) i_q − (B/J) ω_m   (nominal)

with d the unknown acceleration (−τ_L/J plus the model error).  Sampled, as a current estimator
(the measurement of tick k corrects the estimate that tick k uses), with the innovation taken on
the circle:

    ν_k    = wrap(θ_e,meas,k − θhat⁻_e,k)                                   [electrical rad]
    θhat_e = θhat⁻_e,k + l_θ ν_k,   ωhat_m = ωhat⁻_m,k + l_ω ν_k,   dhat = dhat⁻_k + l_d ν_k
    a_k    = g_1 i_q,k − (B/J) ωhat_m + dhat
    θhat⁻_e,k+1 = θhat_e + n_p T ωhat_m + ½ n_p T² a_k,   ωhat⁻_m,k+1 = ωhat_m + T a_k,   dhat⁻_k+1 = dhat

Gains: in per-sample units (angle, n_p T ω, n_p T² d) the error of the prediction obeys
e_{k+1} = A (I − l C) e_k with A = [[1, 1, ½], [0, 1, 1], [0, 0, 1]], C = [1, 0, 0], whose
characteristic polynomial in w = z − 1 is w³ + a_1 w² + (a_2 + a_3/2) w + a_3 with
a_1 = l_1 + l_2 + l_3/2, a_2 = l_2 + l_3, a_3 = l_3.  Three poles at z = e^{−p_i T}, c_i = 1 − e^{−p_i T}:

    l_3 = c_1 c_2 c_3,   l_2 = (c_1 c_2 + c_1 c_3 + c_2 c_3) − 1.5 l_3,   l_1 = (c_1 + c_2 + c_3) − l_2 − l_3/2
    l_θ = l_1,   l_ω = l_2 / (n_p T),   l_d = l_3 / (n_p T²)

(friction left out of the gain design: (B/J) T ≈ 10⁻⁵).

Angle resolution, measured online: a quantised angle leaves white-ish noise of variance q²/12 in ν
(q the quantisation step), whose second difference Δ²ν_k = ν_k − 2ν_{k−1} + ν_{k−2} has variance q²/2;
a smooth transient (a load step) leaves almost nothing there.  So

    s_k = s_{k−1} + (1 − e^{−T/τ_q}) ((Δ²ν_k)² − s_{k−1}),     qhat = √(2 s_k),     τ_q = RESOLUTION_TIME_S

estimates q, and `speed_resolution` = qhat / (n_p T) is in the units of the speed step that one count
per sample means [rad/s].  The innovation is not quite white (the corrections correlate it), so the
estimate runs high: measured at 100 rad/s, 4.6 rad/s for 2048 counts (one count per sample: 3.07),
1.1 for 8192, ≈ 0.7 for the bus's 12-bit angle, below 0.1 for an exact angle (the model error
after a load step).  `bandwidth` p places the angle and speed
poles at p and the disturbance pole at `disturbance_ratio` · p.  A constant d is estimated without
error; a load step shows in ωhat with the lag of the slowest pole.  The quantisation of the angle
passes to ωhat as the sample-to-sample correction l_ω ν: at p = 100 rad/s, 0.03 rad/s per sample for
a 2048-count encoder (its 3 rad/s in the raw difference).  Per tick: plain floats and `math`.

Load feed-forward (`model_feedforward`, both built-in controllers): the q current the nominal model needs
for the reference's acceleration, with the estimated disturbance taken out,

    i_q,ff = (ω_ref' − f_1)/g_1 = (ω_ref' + (B/J) ω − dhat)/g_1,     f_1 = −(B/J) ω + dhat

the backstepping law's −f_1/g_1 term (control-law.md §4: dhat in the known part f_1), and the cascaded
PI's feed-forward when `load_feedforward` is on (dhat = 0 otherwise).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.compiled import kernel, remainder
from controllers.gains import require_positive

_TAU = 2.0 * math.pi
#: time constant of the running estimate of the angle's quantisation step [s]
RESOLUTION_TIME_S = 0.2


@dataclass(frozen=True)
class SpeedEstimatorPars:
    """bandwidth p [rad/s] of the angle and speed poles; the disturbance pole at disturbance_ratio · p."""

    bandwidth: float = 100.0
    disturbance_ratio: float = 1.0

    def __post_init__(self) -> None:
        require_positive(self, "bandwidth", "disturbance_ratio")


def estimator_gains(bandwidths: tuple[float, float, float], n_p: float, dt: float) -> tuple[float, float, float]:
    """(l_θ, l_ω, l_d) placing the prediction-error poles at z = e^{−p_i dt} (module docstring)."""
    c_1, c_2, c_3 = (1.0 - math.exp(-p * dt) for p in bandwidths)
    l_3 = c_1 * c_2 * c_3
    l_2 = (c_1 * c_2 + c_1 * c_3 + c_2 * c_3) - 1.5 * l_3
    l_1 = (c_1 + c_2 + c_3) - l_2 - 0.5 * l_3
    return l_1, l_2 / (n_p * dt), l_3 / (n_p * dt * dt)


def speed_estimator_for(gains, n_p: float, B_J: float) -> SpeedEstimator | None:
    """The estimator a controller's gains ask for (`speed_estimator`, `estimator_bandwidth`,
    `estimator_disturbance_ratio`), None when `speed_estimator` is off."""
    if not gains.speed_estimator:
        return None
    return SpeedEstimator(SpeedEstimatorPars(gains.estimator_bandwidth, gains.estimator_disturbance_ratio), n_p, B_J)


class SpeedEstimator:
    """`update(θ_e,meas, ω_m,meas, i_q, g_1, dt)` → (θhat_e, ωhat_m) for this tick; `d_hat` [rad/s²] after it.

    The first update (after construction or `reset()`) starts at the measured angle and speed; later
    updates read only the angle.
    """

    __slots__ = ("pars", "n_p", "B_J", "theta_e", "omega_m", "speed_resolution", "state", "gains", "_dt")

    def __init__(self, pars: SpeedEstimatorPars, n_p: float, B_J: float) -> None:
        if not n_p > 0.0:
            raise ValueError(f"n_p must be > 0, got {n_p!r}")
        self.pars = pars
        self.n_p = n_p
        self.B_J = B_J
        self._dt = -1.0
        #: (l_θ, l_ω, l_d, resolution weight 1 − e^{−T/τ_q}) for the last dt
        self.gains = (0.0, 0.0, 0.0, 0.0)
        self.reset()

    def reset(self) -> None:
        self.theta_e = 0.0
        self.omega_m = 0.0
        self.speed_resolution = 0.0
        #: `estimator_update`'s state: (started 0/1, θhat⁻_e, ωhat⁻_m, dhat, ν_k−1, ν_k−2, s_k−1)
        self.state = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    @property
    def d_hat(self) -> float:
        """The disturbance estimate dhat [rad/s²] after the last update."""
        return self.state[3]

    def gains_for(self, dt: float) -> tuple[float, float, float, float]:
        """`gains` for the sample period dt [s] (computed when dt changes)."""
        if dt != self._dt:
            p = self.pars.bandwidth
            self._dt = dt
            self.gains = (*estimator_gains((p, p, p * self.pars.disturbance_ratio), self.n_p, dt),
                          1.0 - math.exp(-dt / RESOLUTION_TIME_S))
        return self.gains

    def update(self, theta_e_meas: float, omega_m_meas: float, i_q: float, g_1: float,
               dt: float) -> tuple[float, float]:
        """Correct with the angle of this tick, predict the next; returns (θhat_e, ωhat_m) of this tick."""
        out = estimator_update(theta_e_meas, omega_m_meas, i_q, g_1, dt, self.n_p, self.B_J, *self.gains_for(dt),
                               *self.state)
        self.state = out[:7]
        self.theta_e, self.omega_m, self.speed_resolution = out[7:]
        return self.theta_e, self.omega_m


@kernel
def estimator_update(theta_e_meas: float, omega_m_meas: float, i_q: float, g_1: float, dt: float, n_p: float,
                     B_J: float, l_theta: float, l_omega: float, l_d: float, resolution_weight: float,
                     started: float, theta_pred: float, omega_pred: float, d_hat: float, nu_1: float, nu_2: float,
                     power: float) -> tuple[float, float, float, float, float, float, float, float, float, float]:
    """One tick of the estimator (module docstring): correct the prediction (θhat⁻_e, ωhat⁻_m, dhat⁻) with
    the measured angle, predict the next tick, update the running resolution estimate. Not `started`: the
    prediction starts at the measured angle and speed. Returns the next state (1.0, θhat⁻_e, ωhat⁻_m, dhat,
    ν_k, ν_k−1, s_k) and this tick's (θhat_e, ωhat_m, speed_resolution)."""
    if not started:
        theta_pred = theta_e_meas
        omega_pred = omega_m_meas
    innovation = remainder(theta_e_meas - theta_pred, _TAU)
    second_difference = innovation - 2.0 * nu_1 + nu_2
    power += resolution_weight * (second_difference * second_difference - power)
    speed_resolution = math.sqrt(2.0 * power) / (n_p * dt)
    theta_e = theta_pred + l_theta * innovation
    omega_m = omega_pred + l_omega * innovation
    d_hat = d_hat + l_d * innovation
    accel = g_1 * i_q - B_J * omega_m + d_hat
    theta_pred = remainder(theta_e + n_p * dt * (omega_m + 0.5 * dt * accel), _TAU)
    omega_pred = omega_m + dt * accel
    return 1.0, theta_pred, omega_pred, d_hat, innovation, nu_1, power, theta_e, omega_m, speed_resolution


@kernel
def model_feedforward(omega_m_ref_dot: float, omega_m: float, d_hat: float, B_J: float, g_1: float) -> float:
    """i_q,ff = (ω_ref' + (B/J) ω − dhat)/g_1 [A] (module docstring); dhat = 0: no load feed-forward."""
    return (omega_m_ref_dot + B_J * omega_m - d_hat) / g_1
