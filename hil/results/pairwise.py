"""numpy's float64 sum, fed in pieces: the same bits as `np.add.reduce` (and so `np.mean`) of the whole array.

numpy sums a contiguous float64 array pairwise (numpy/_core/src/umath/loops_utils.h.src, `pairwise_sum`):

    S(x[0:n]) = 0 + Σ x_i in order                                   n < 8
              = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
                + x[n − n mod 8] + … + x[n − 1]                        8 ≤ n ≤ 128,  r_j = x_j + x_{j+8} + … (in order)
              = S(x[0:h]) + S(x[h:n]),  h = ⌊n/2⌋ − (⌊n/2⌋ mod 8)       n > 128

so the tree, and therefore the rounding, depends on n alone.  `PairwiseSum(n)` walks that tree leaf by leaf
as the values come (O(log n) partial sums held, plus at most one leaf of values), so a run's whole-column
means can be computed from its trace's chunks and still equal the in-memory ones to the bit
(tests/hil/results/test_pairwise.py checks it against np.add.reduce).
"""

from __future__ import annotations

import numpy as np

#: numpy's PW_BLOCKSIZE: the largest leaf of its pairwise tree
LEAF = 128
_ADD = -1


def leaf_sum(x: np.ndarray) -> float:
    """numpy's sum of one leaf (x.size ≤ LEAF), as its unrolled loop does it."""
    n = x.size
    if n < 8:
        s = 0.0
        for v in x.tolist():
            s += v
        return s
    m = n - n % 8
    r = np.add.reduce(x[:m].reshape(-1, 8), axis=0).tolist()  # r_j = x_j + x_{j+8} + …, in order
    s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for v in x[m:].tolist():
        s += v
    return s


class PairwiseSum:
    """The sum of `n` float64 values given in order, in pieces of any size (`add`); `value()` once all n are in."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._seen = 0
        self._todo = [n] if n > LEAF else []  # subtrees still to visit (top: next) and _ADD marks
        self._leaf = n if 0 < n <= LEAF else 0  # the size of the leaf being filled (0: none)
        self._partial: list[float] = []  # sums of finished subtrees not yet added
        self._held = np.empty(0)  # values of the current leaf not yet summed
        if self._todo:
            self._leaf = self._next_leaf()

    def _next_leaf(self) -> int:
        """Add the finished pairs, split subtrees down to the next leaf; its size (0 when the tree is done)."""
        while self._todo:
            m = self._todo.pop()
            if m == _ADD:
                right = self._partial.pop()
                self._partial.append(self._partial.pop() + right)
            elif m <= LEAF:
                return m
            else:
                h = m // 2
                h -= h % 8
                self._todo.extend((_ADD, m - h, h))
        return 0

    def add(self, values: np.ndarray) -> None:
        """The next values, in order (float64)."""
        values = np.asarray(values, dtype=np.float64)
        if values.size == 0:
            return
        self._seen += values.size
        if self._seen > self.n:
            raise ValueError(f"PairwiseSum({self.n}) got {self._seen} values")
        x = np.concatenate((self._held, values)) if self._held.size else values
        i = 0
        while self._leaf and x.size - i >= self._leaf:
            self._partial.append(leaf_sum(x[i:i + self._leaf]))
            i += self._leaf
            self._leaf = self._next_leaf()
        self._held = x[i:].copy()

    def value(self) -> float:
        """The sum (np.add.reduce of the n values); an error before all of them came."""
        if self._seen != self.n:
            raise ValueError(f"PairwiseSum({self.n}) has {self._seen} values")
        if self.n == 0:
            return 0.0
        return self._partial[0]
