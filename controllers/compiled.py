"""`kernel`: how the bench compiles its models, and the few numerical helpers the kernels share.

Every equation of the plant and of the built-in laws is written once, as a function over plain
floats (and tuples of them) decorated with `kernel`: numba's ``njit(cache=True)`` — machine code,
cached on disk beside the source (``__pycache__``), compiled on the first call or loaded from the
cache. With ``NUMBA_DISABLE_JIT=1`` in the environment `kernel` is the identity and numba is not
even imported: the same source runs interpreted (the micro-VM, which runs under TCG, does this; so
can a debugger). Nothing compiles inside a run: `hil.engine.warmup` calls every kernel once before
the first tick.

Only operations whose compiled and interpreted results are the same floats are used: IEEE
arithmetic in source order (no fast-math, no contraction), libm's ``cos``/``sin``/``exp``/``sqrt``,
``math.copysign``/``hypot``/``isfinite`` and float ``%`` (C ``fmod`` for non-negative operands).
"""

from __future__ import annotations

import math
import os

#: True when NUMBA_DISABLE_JIT is set to anything but "0": the kernels run as plain Python
JIT_DISABLED = os.environ.get("NUMBA_DISABLE_JIT", "0").strip() not in ("", "0")

if JIT_DISABLED:
    def kernel(function):
        """Interpreted: the function itself."""
        return function
else:
    import numpy as np
    from numba import njit

    kernel = njit(cache=True, nogil=True)


def _remainder(x: float, y: float) -> float:
    """IEEE remainder x − n y, n the integer nearest x / y (ties to even), exact: CPython's
    ``math.remainder`` algorithm step by step (``%`` on non-negative floats is C ``fmod``)."""
    if math.isfinite(x) and math.isfinite(y):
        abs_x = abs(x)
        abs_y = abs(y)
        m = abs_x % abs_y
        c = abs_y - m
        if m < c:
            r = m
        elif m > c:
            r = -c
        else:
            r = m - 2.0 * ((0.5 * (abs_x - m)) % abs_y)
        return math.copysign(1.0, x) * r
    if math.isnan(x):
        return x
    return math.nan


def _fmod(x: float, y: float) -> float:
    """C fmod: x − n y, n = trunc(x / y), exact, with the sign of x (|x| % |y| is fmod of the magnitudes)."""
    return math.copysign(abs(x) % abs(y), x)


def _nextafter(x: float, y: float) -> float:
    """The float next to x towards y (C nextafter)."""
    return np.nextafter(x, y)


#: nextafter(x, y): math.nextafter itself when interpreted, compiled otherwise
nextafter = math.nextafter if JIT_DISABLED else kernel(_nextafter)
#: fmod(x, y): math.fmod itself when interpreted, compiled otherwise
fmod = math.fmod if JIT_DISABLED else kernel(_fmod)
#: remainder(x, y): math.remainder itself when interpreted (the same floats, one C call), compiled otherwise
remainder = math.remainder if JIT_DISABLED else kernel(_remainder)
