"""The smooth terms shared by every layer of the adaptive backstepping law (control-law.md §2)."""

from __future__ import annotations

import math

from controllers.compiled import kernel


@kernel
def paper_epsilon(t: float, o: float, lam: float) -> float:
    """ε(t) = o / (t² + λ): the paper's integrable smoothing function, before any floor."""
    return o / (t * t + lam)


@kernel
def smoothing_epsilon(t: float, o: float, lam: float, floor: float) -> float:
    """ε(t) = max(o / (t² + λ), floor): the paper's integrable ε with a floor for sampled use."""
    return max(paper_epsilon(t, o, lam), floor)


@kernel
def robust_term(theta_hat: float, eta: float, eps: float) -> float:
    """θhat η / √(η² + ε²): the smooth replacement of θhat·sign(η)."""
    return theta_hat * eta / math.sqrt(eta * eta + eps * eps)


@kernel
def filter_compensation(eta: float, d: float, eps: float) -> float:
    """η d² / √(η² d² + ε²): dominates g_i η_i e_i since |e_i| < w_i ≤ d_i."""
    return eta * d * d / math.sqrt(eta * eta * d * d + eps * eps)


@kernel
def adaptation_rate(eta: float, r: float, eps: float) -> float:
    """θhat' = η² / (r √(η² + ε²)) ≥ 0."""
    return eta * eta / (r * math.sqrt(eta * eta + eps * eps))
