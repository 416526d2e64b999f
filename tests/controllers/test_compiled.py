"""The compiled helpers are the math module's functions float for float (controllers/compiled.py), so a
kernel's answers do not depend on whether it runs compiled or interpreted."""

import math

import pytest
from hypothesis import given, settings, strategies as st

from controllers.compiled import (JIT_DISABLED, _fmod, _hypot, _remainder, fmod, hypot, kernel_constants, remainder,
                                  surely_within)

anything = st.floats(allow_nan=True, allow_infinity=True)
finite = st.floats(allow_nan=False, allow_infinity=False)
TAU = 2.0 * math.pi


def same(a: float, b: float) -> bool:
    return (a == b and math.copysign(1.0, a) == math.copysign(1.0, b)) or (math.isnan(a) and math.isnan(b))


@settings(deadline=None, max_examples=2000)
@given(anything, anything)
def test_hypot_is_math_hypot(x, y):
    assert same(hypot(x, y), math.hypot(x, y))
    assert same(_hypot(x, y), math.hypot(x, y))


@pytest.mark.parametrize("x, y", [(math.nan, math.inf), (-math.inf, math.nan), (math.nan, 1.0), (0.0, 5e-324), (5e-324, 5e-324), (1e-310, 3e-309), (1e308, 1e308), (3.0, 4.0)])
def test_hypot_at_the_edges_of_the_range(x, y):
    assert same(hypot(x, y), math.hypot(x, y))


@settings(deadline=None, max_examples=3000)
@given(anything, anything, st.floats(min_value=0.0, allow_infinity=False) | st.sampled_from([1.0, 100.0, 5e-324]),
       st.floats(min_value=-1e-6, max_value=1e-6))
def test_surely_within_only_says_so_when_hypot_agrees(x, y, r, nudge):
    """surely_within(x, y, r) ⇒ hypot(x, y) < r, also for r a hair above |(x, y)| (the decisions it shortcuts)."""
    for radius in (r, abs(math.hypot(x, y) * (1.0 + nudge)) if math.isfinite(math.hypot(x, y)) else r):
        if surely_within(x, y, radius):
            assert math.hypot(x, y) < radius


def test_surely_within_is_true_well_inside_and_false_at_the_edge():
    assert surely_within(3.0, 4.0, 5.0 * (1.0 + 1e-8)) and not surely_within(3.0, 4.0, 5.0)
    assert not surely_within(math.nan, 0.0, 1.0) and not surely_within(1e200, 1e200, math.inf)
    assert not surely_within(9.067992494798956e-161, 9.067992494798956e-161, 1.2824077969642122e-160)  # subnormal


@settings(deadline=None, max_examples=2000)
@given(finite, st.sampled_from([TAU, math.pi / 3.0, 1.0, 1e-3]) | st.floats(min_value=1e-300, max_value=1e300))
def test_remainder_and_fmod_are_the_math_module_s(x, y):
    assert same(remainder(x, y), math.remainder(x, y))
    assert same(_remainder(x, y), math.remainder(x, y))
    assert same(fmod(x, y), math.fmod(x, y))
    assert same(_fmod(x, y), math.fmod(x, y))


def test_remainder_ties_go_to_the_even_multiple():
    for k in range(-5, 6):
        assert same(remainder((k + 0.5) * 2.0, 2.0), math.remainder((k + 0.5) * 2.0, 2.0))
    assert remainder(3.0 * math.pi, TAU) == math.remainder(3.0 * math.pi, TAU)


def test_kernel_constants_make_numbers_floats_and_keep_flags():
    values = kernel_constants(10, 2.5, True, False, 0)
    assert values == (10.0, 2.5, True, False, 0.0)
    assert [type(v) for v in values] == [float, float, bool, bool, float]


@pytest.mark.skipif(JIT_DISABLED, reason="interpreted: the helpers are the math module's own functions")
def test_the_helpers_are_compiled():
    assert hasattr(hypot, "py_func") and hasattr(remainder, "py_func") and hasattr(fmod, "py_func")
