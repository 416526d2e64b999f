"""The enhanced command filter of Wang & Liu (2026), in continuous and discrete time.

Continuous time, filter error e = αhat − α, bound w, gain ξ:

    αhat' = F(e),   F(e) = −ξ e − e / (2 w² − 2 e²).

Discrete time (backward Euler on e, control-law.md §5): with α_k the new input,

    e_k − T F(e_k) = αhat_{k−1} − α_k,   αhat_k = α_k + e_k,   αhat'_k = F(e_k).

G(e) = e − T F(e) is odd, strictly increasing on (−w, w) and covers every real
number, so exactly one root e_k lies in (−w, w) whatever T > 0 and whatever the
jump of α: the barrier |e| < w holds by construction.  Multiplying G(e) = c by
(w² − e²) > 0 gives the cubic root problem

    Q(e) = (w − e)(w + e)((1 + ξT) e − c) + (T/2) e = 0,

which is well conditioned right up to the barrier; it is solved by Newton's
method safeguarded with bisection on a bracket whose sign change is that of
G(e) − c.
"""

from __future__ import annotations

import math

from controllers.compiled import kernel, nextafter
from dataclasses import dataclass

_MAX_ITERATIONS = 100
_REL_TOL = 1.0e-13
_ABS_TOL = 8.0e-16


@dataclass(frozen=True)
class CommandFilterPars:
    """Filter bound w (|e| < w, units of α) and gain ξ [1/s]."""

    w: float = 1.0
    xi: float = 1.0

    def __post_init__(self) -> None:
        if not (self.w > 0.0 and math.isfinite(self.w)):
            raise ValueError(f"command filter bound w must be positive and finite, got {self.w!r}")
        if not (self.xi >= 0.0 and math.isfinite(self.xi)):
            raise ValueError(f"command filter gain xi must be non-negative and finite, got {self.xi!r}")


@kernel
def filter_rate(e: float, w: float, xi: float) -> float:
    """F(e) = −ξ e − e / (2 (w − e)(w + e)): the filter's right-hand side αhat' for |e| < w."""
    return -xi * e - e / (2.0 * (w - e) * (w + e))


@kernel
def backward_euler_error(c: float, w: float, xi: float, dt: float) -> float:
    """The unique e in (−w, w) solving e − dt·F(e) = c (c = αhat_{k−1} − α_k).

    The root has the sign of c and, since 1/(w² − e²) ≥ 1/w²,
    |e| ≤ |c| / (1 + ξ dt + dt/(2 w²)), which starts the bracket (and Newton's
    iteration, which from the right of the root of the convex G never overshoots); the returned |e| is strictly below w even when the exact root lies
    within one floating-point step of the barrier.
    """
    if c == 0.0:
        return 0.0
    target = abs(c)
    a = 1.0 + xi * dt
    b = 0.5 * dt
    below_w = nextafter(w, 0.0)
    lo = 0.0
    hi = min(target / (a + b / (w * w)), below_w)
    e = hi
    for _ in range(_MAX_ITERATIONS):
        gap = (w - e) * (w + e)
        lin = a * e - target
        q = gap * lin + b * e
        if q > 0.0:
            hi = e
        elif q < 0.0:
            lo = e
        else:
            break
        step = q / (gap * a - 2.0 * e * lin + b)
        tol = max(_REL_TOL * min(e, w - e), _ABS_TOL * w)
        if abs(step) <= tol:
            e = min(max(e - step, lo), hi)
            break
        e -= step
        if not lo < e < hi:
            e = 0.5 * (lo + hi)
        if hi - lo <= tol:
            break
    e = min(e, below_w)
    return e if c > 0.0 else -e


class CommandFilter:
    """Sampled enhanced command filter; state αhat and error e = αhat − α.

    `step(alpha, dt)` returns (αhat_k, αhat'_k) with |e_k| < w guaranteed.
    """

    __slots__ = ("w", "xi", "alpha_hat", "e")

    def __init__(self, pars: CommandFilterPars) -> None:
        self.w = pars.w
        self.xi = pars.xi
        self.alpha_hat = 0.0
        self.e = 0.0

    def reset(self, alpha: float = 0.0) -> None:
        """αhat(0) = α(0), so e(0) = 0."""
        self.alpha_hat = alpha
        self.e = 0.0

    def step(self, alpha: float, dt: float) -> tuple[float, float]:
        """Advance one sample with new input α_k; return (αhat_k, αhat'_k) (`command_filter_step`)."""
        self.alpha_hat, alpha_hat_dot, self.e = command_filter_step(self.alpha_hat, alpha, self.w, self.xi, dt)
        return self.alpha_hat, alpha_hat_dot


@kernel
def command_filter_step(alpha_hat: float, alpha: float, w: float, xi: float, dt: float) -> tuple[float, float, float]:
    """One backward-Euler sample: e_k from `backward_euler_error`, αhat_k = α_k + e_k, αhat'_k = F(e_k);
    returns (αhat_k, αhat'_k, e_k)."""
    e = backward_euler_error(alpha_hat - alpha, w, xi, dt)
    return alpha + e, filter_rate(e, w, xi), e
