"""The compiled helpers are the math module's functions float for float (controllers/compiled.py), so a
kernel's answers do not depend on whether it runs compiled or interpreted."""

import math

import pytest
from hypothesis import given, settings, strategies as st

from controllers.compiled import JIT_DISABLED, _fmod, _hypot, _remainder, fmod, hypot, kernel_constants, remainder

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
