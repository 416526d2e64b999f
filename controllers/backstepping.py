"""Generic strict-feedback adaptive backstepping with enhanced command filters (control-law.md §2).

Plant, n ≥ 2 states:  x_i' = g_i x_{i+1} + f_i + Δf_i,  x_n' = g_n u + f_n + Δf_n.
With αhat_0 = x_d, η_i = x_i − αhat_{i−1} and ε = ε(t):

    α_1 = (−k_1 η_1 − f_1 + x_d' − θhat_1 η_1/√(η_1²+ε²)) / g_1 − η_1 d_1²/√(η_1² d_1² + ε²)
    α_i = (−k_i η_i − f_i + αhat_{i−1}' − g_{i−1} η_{i−1} − θhat_i η_i/√(η_i²+ε²)) / g_i
          − η_i d_i²/√(η_i² d_i² + ε²)                                        i = 2..n−1
    u   = (−k_n η_n − f_n + αhat_{n−1}' − g_{n−1} η_{n−1} − θhat_n η_n/√(η_n²+ε²)) / g_n
    θhat_i' = η_i² / (r_i √(η_i² + ε²))

each α_i passing through an enhanced command filter (w_i, ξ_i) that yields αhat_i
and αhat_i'.  Digital additions (§5), all off by default: a floor on ε, a dead
zone |η_1| < dead_zone that stops every θhat_i, and an upper bound θhat_i ≤ θ_max
(projection).  `AdaptiveBackstepping` gives the continuous-time right-hand side
(for scipy); `SampledBackstepping` the sampled controller (backward-Euler filters,
forward-Euler adaptation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

from controllers.command_filter import CommandFilter, CommandFilterPars, filter_rate
from controllers.smoothing import adaptation_rate, filter_compensation, robust_term, smoothing_epsilon

StateFunction = Callable[[Sequence[float]], float]


@dataclass(frozen=True)
class StrictFeedbackModel:
    """Known part of the plant: f[i](x) and g[i](x) for i = 0..n−1 (paper's i = 1..n)."""

    f: tuple[StateFunction, ...]
    g: tuple[StateFunction, ...]

    def __post_init__(self) -> None:
        if len(self.f) != len(self.g) or len(self.f) < 2:
            raise ValueError(f"need n >= 2 pairs (f_i, g_i), got {len(self.f)} f and {len(self.g)} g")

    @property
    def n(self) -> int:
        return len(self.f)

    def rates(self, x: Sequence[float], u: float) -> list[float]:
        """x' = g_i x_{i+1} + f_i, with x_{n+1} = u."""
        n = self.n
        return [self.g[i](x) * (x[i + 1] if i + 1 < n else u) + self.f[i](x) for i in range(n)]


@dataclass(frozen=True)
class BacksteppingGains:
    """Gains of the n-state law: k, r (n each); d, w, ξ (n−1 each, d_i ≥ w_i); ε and adaptation shaping."""

    k: tuple[float, ...]
    d: tuple[float, ...]
    w: tuple[float, ...]
    xi: tuple[float, ...]
    r: tuple[float, ...]
    o: float = 1.0
    lam: float = 1.0
    eps_floor: float = 0.0
    dead_zone: float = 0.0
    theta_max: float = math.inf

    def __post_init__(self) -> None:
        n = len(self.k)
        if n < 2 or len(self.r) != n or not len(self.d) == len(self.w) == len(self.xi) == n - 1:
            raise ValueError("need len(k) = len(r) = n >= 2 and len(d) = len(w) = len(xi) = n - 1")
        if min(self.k) <= 0.0 or min(self.r) <= 0.0:
            raise ValueError("k_i and r_i must be positive")
        if any(d_i < w_i for d_i, w_i in zip(self.d, self.w)):
            raise ValueError("the law needs d_i >= w_i")
        if self.o <= 0.0 or self.lam <= 0.0 or self.eps_floor < 0.0 or self.dead_zone < 0.0 or self.theta_max < 0.0:
            raise ValueError("o and lam must be positive; eps_floor, dead_zone, theta_max non-negative")

    @property
    def filters(self) -> tuple[CommandFilterPars, ...]:
        return tuple(CommandFilterPars(w=w_i, xi=xi_i) for w_i, xi_i in zip(self.w, self.xi))

    def epsilon(self, t: float) -> float:
        return smoothing_epsilon(t, self.o, self.lam, self.eps_floor)


FilterOutput = Callable[[int, float], tuple[float, float]]


class AdaptiveBackstepping:
    """The law of control-law.md §2 for a `StrictFeedbackModel`; continuous-time form.

    Controller state z = (αhat_1..αhat_{n−1}, θhat_1..θhat_n).
    """

    def __init__(self, model: StrictFeedbackModel, gains: BacksteppingGains) -> None:
        if model.n != len(gains.k):
            raise ValueError(f"model has n = {model.n} states, gains are for n = {len(gains.k)}")
        self.model = model
        self.gains = gains
        self.n = model.n

    def sweep(self, eps: float, x: Sequence[float], x_d: float, x_d_dot: float,
              theta_hat: Sequence[float], filter_output: FilterOutput) -> tuple[float, list[float], list[float]]:
        """Evaluate α_1..α_{n−1} and u in order at ε = eps; `filter_output(i, α_i)` returns (αhat_i, αhat_i').

        Returns (u, η, α).
        """
        f, g = self.model.f, self.model.g
        k, d = self.gains.k, self.gains.d
        last = self.n - 1
        ref, ref_dot = x_d, x_d_dot
        coupling = 0.0
        etas: list[float] = []
        alphas: list[float] = []
        u = math.nan
        for i in range(self.n):
            eta = x[i] - ref
            g_i = g[i](x)
            v = -k[i] * eta - f[i](x) + ref_dot - coupling - robust_term(theta_hat[i], eta, eps)
            etas.append(eta)
            if i == last:
                u = v / g_i
                break
            alpha = v / g_i - filter_compensation(eta, d[i], eps)
            alphas.append(alpha)
            ref, ref_dot = filter_output(i, alpha)
            coupling = g_i * eta
        return u, etas, alphas

    def adaptation_rates(self, etas: Sequence[float], theta_hat: Sequence[float], eps: float) -> list[float]:
        """θhat_i' with the dead zone on |η_1| and the projection θhat_i ≤ θ_max."""
        gains = self.gains
        if abs(etas[0]) < gains.dead_zone:
            return [0.0] * self.n
        return [0.0 if theta_hat[i] >= gains.theta_max else adaptation_rate(etas[i], gains.r[i], eps)
                for i in range(self.n)]

    def _continuous_sweep(self, eps: float, x: Sequence[float], x_d: float, x_d_dot: float,
                          z: Sequence[float]) -> tuple[float, list[float], list[float], list[float]]:
        """Sweep with the filters in continuous time: αhat_i from z, αhat_i' = F(αhat_i − α_i).

        Returns (u, η, e, αhat').
        """
        m = self.n - 1
        alpha_hat = z[:m]
        gains = self.gains
        errors = [0.0] * m
        alpha_hat_dot = [0.0] * m

        def continuous_filter(i: int, alpha: float) -> tuple[float, float]:
            errors[i] = alpha_hat[i] - alpha
            alpha_hat_dot[i] = filter_rate(errors[i], gains.w[i], gains.xi[i])
            return alpha_hat[i], alpha_hat_dot[i]

        u, etas, _ = self.sweep(eps, x, x_d, x_d_dot, z[m:], continuous_filter)
        return u, etas, errors, alpha_hat_dot

    def rhs(self, t: float, x: Sequence[float], x_d: float, x_d_dot: float,
            z: Sequence[float]) -> tuple[float, list[float]]:
        """Continuous time: (u, z') for controller state z = (αhat_1.., θhat_1..)."""
        eps = self.gains.epsilon(t)
        u, etas, _, alpha_hat_dot = self._continuous_sweep(eps, x, x_d, x_d_dot, z)
        return u, alpha_hat_dot + self.adaptation_rates(etas, z[self.n - 1:], eps)

    def tracking(self, t: float, x: Sequence[float], x_d: float, x_d_dot: float,
                 z: Sequence[float]) -> tuple[list[float], list[float]]:
        """(η, e) at a continuous-time state, e_i = αhat_i − α_i (for reporting)."""
        _, etas, errors, _ = self._continuous_sweep(self.gains.epsilon(t), x, x_d, x_d_dot, z)
        return etas, errors

    def initial_state(self, t0: float, x0: Sequence[float], x_d0: float, x_d_dot0: float) -> list[float]:
        """z(t0) with θhat = 0 and αhat_i(t0) = α_i(t0) (so e_i(t0) = 0)."""
        theta_hat = [0.0] * self.n

        def exact_filter(_: int, alpha: float) -> tuple[float, float]:
            return alpha, 0.0

        _, _, alphas = self.sweep(self.gains.epsilon(t0), x0, x_d0, x_d_dot0, theta_hat, exact_filter)
        return alphas + theta_hat


class SampledBackstepping:
    """The same law sampled at dt: backward-Euler command filters, forward-Euler θhat with projection.

    `step(x, x_d, x_d_dot, dt)` returns u_k; ε uses t_k = k·dt since `reset`.
    """

    def __init__(self, model: StrictFeedbackModel, gains: BacksteppingGains) -> None:
        self.law = AdaptiveBackstepping(model, gains)
        self.filters = [CommandFilter(p) for p in gains.filters]
        self.reset()

    def reset(self) -> None:
        self.t = 0.0
        self.theta_hat = [0.0] * self.law.n
        self.eta = [0.0] * self.law.n
        self.alpha = [0.0] * (self.law.n - 1)
        self._dt = 0.0
        self._started = False

    @property
    def e(self) -> list[float]:
        """Filter errors e_i = αhat_i − α_i of the last step (|e_i| < w_i)."""
        return [f.e for f in self.filters]

    def _filter_output(self, i: int, alpha: float) -> tuple[float, float]:
        if not self._started:
            self.filters[i].reset(alpha)
            return alpha, 0.0
        return self.filters[i].step(alpha, self._dt)

    def step(self, x: Sequence[float], x_d: float, x_d_dot: float, dt: float) -> float:
        self._dt = dt
        law = self.law
        eps = law.gains.epsilon(self.t)
        u, self.eta, self.alpha = law.sweep(eps, x, x_d, x_d_dot, self.theta_hat, self._filter_output)
        self._started = True
        rates = law.adaptation_rates(self.eta, self.theta_hat, eps)
        theta_max = law.gains.theta_max
        self.theta_hat = [min(th + dt * rate, theta_max) for th, rate in zip(self.theta_hat, rates)]
        self.t += dt
        return u
