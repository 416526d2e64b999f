"""The search space comes from the gains dataclass: bounds and scale beside each gain, a clear error without."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from controllers.foc_backstepping import BacksteppingFocGains
from controllers.foc_cascade_pi import CascadePiGains
from hil.errors import ConfigError
from hil.tuning.space import distributions, search_space


def test_the_cascade_pi_declares_its_bandwidths_on_a_log_scale():
    space = {d.name: d for d in search_space("cascade-pi", CascadePiGains)}
    assert set(space) == {"speed_bandwidth", "current_bandwidth", "decoupling_feedback", "advance_margin_s",
                          "estimator_bandwidth", "estimator_disturbance_ratio"}
    assert (space["speed_bandwidth"].low, space["speed_bandwidth"].high, space["speed_bandwidth"].log) == (10.0, 150.0, True)
    assert not space["decoupling_feedback"].log
    dists = distributions(tuple(space.values()))
    assert dists["current_bandwidth"].log and dists["current_bandwidth"].high == 450.0


def test_every_shipped_default_lies_inside_its_bounds():
    for name, cls in (("cascade-pi", CascadePiGains), ("backstepping", BacksteppingFocGains)):
        defaults = cls()
        assert all(d.contains(getattr(defaults, d.name)) for d in search_space(name, cls)), name


@dataclass(frozen=True)
class _Untuned:
    gain: float = 1.0


@dataclass(frozen=True)
class _IntGain:
    samples: int = field(default=2, metadata={"tune": (0, 4, "linear")})
    rate: float = field(default=1.0, metadata={"tune": (0.0, 10.0, "log")})


def test_a_controller_without_a_space_is_told_how_to_declare_one():
    with pytest.raises(ConfigError) as exc:
        search_space("mine", _Untuned)
    assert exc.value.key == "--controller" and "declares no search space" in exc.value.problem
    assert "metadata={'tune': (low, high, 'log')}" in exc.value.hint


def test_a_log_scale_from_zero_is_refused_naming_the_field():
    with pytest.raises(ConfigError, match=r"_IntGain\.rate.*log scale needs low > 0"):
        search_space("mine", _IntGain)
