"""PairwiseSum: numpy's float64 sum of a whole array, to the bit, from the array in pieces."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.results.pairwise import PairwiseSum


def _summed(x: np.ndarray, cuts: list[int]) -> float:
    total = PairwiseSum(x.size)
    for a, b in zip([0, *cuts], [*cuts, x.size]):
        total.add(x[a:b])
    return total.value()


@settings(deadline=None, max_examples=200)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(0, 5000), pieces=st.integers(0, 12))
def test_the_sum_in_pieces_is_numpys_sum_of_the_whole_array(seed, n, pieces):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal(n) * 10.0 ** rng.uniform(-8, 8, n)  # magnitudes far apart: any other order rounds apart
    cuts = sorted(int(c) for c in rng.integers(0, n + 1, pieces))
    assert _summed(x, cuts) == float(np.add.reduce(x))


def test_a_long_sum_in_chunks_of_a_trace_is_numpys_and_an_other_order_is_not():
    """An hour at 1 kHz in 4 096-row chunks; the chunks' sums added up would differ (so the test can fail)."""
    rng = np.random.default_rng(7)
    x = rng.standard_normal(3_600_000) * 10.0 ** rng.uniform(-6, 6, 3_600_000)
    cuts = list(range(4096, x.size, 4096))
    assert _summed(x, cuts) == float(np.add.reduce(x))
    assert sum(float(np.add.reduce(x[a:a + 4096])) for a in range(0, x.size, 4096)) != float(np.add.reduce(x))


def test_too_many_or_too_few_values_are_errors():
    total = PairwiseSum(3)
    total.add(np.ones(2))
    with pytest.raises(ValueError, match="has 2 values"):
        total.value()
    with pytest.raises(ValueError, match="got 4 values"):
        total.add(np.ones(2))
