"""`kernel`: how the bench compiles its models, and the few numerical helpers the kernels share.

Every equation of the plant and of the built-in laws is written once, as a function over plain
floats (and tuples of them) decorated with `kernel`: numba's ``njit(cache=True)`` — machine code,
cached on disk (`CACHE_DIR`: one directory per digest of the kernel sources, under
``~/.cache/pmsm-bench/numba`` unless NUMBA_CACHE_DIR is set), compiled on the first call or loaded
from the cache. With ``NUMBA_DISABLE_JIT=1`` in the environment `kernel` is the identity and numba is not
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
    import hashlib
    from pathlib import Path

    def _cache_dir() -> str:
        """numba's cache for this exact source: a directory named by a digest of every module of controllers/
        and plant_emulator/ (numba checks only the timestamp of a kernel's own file, so a kernel compiled
        with an older version of a kernel it calls from another module would otherwise load stale)."""
        digest = hashlib.sha256()
        here = Path(__file__).resolve().parent
        for package in (here, here.parent / "plant_emulator"):
            for path in sorted(package.glob("*.py")):
                digest.update(path.name.encode())
                digest.update(path.read_bytes())
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
        return str(base / "pmsm-bench" / "numba" / digest.hexdigest()[:16])

    #: where the compiled kernels are cached: NUMBA_CACHE_DIR if set, else one directory per source digest
    CACHE_DIR = os.environ.get("NUMBA_CACHE_DIR") or _cache_dir()
    os.environ["NUMBA_CACHE_DIR"] = CACHE_DIR
    import numba
    import numpy as np
    from numba import njit

    numba.config.CACHE_DIR = CACHE_DIR

    kernel = njit(cache=True)  # holding the GIL: a release per sub-µs call would hand it to other threads


def seal(*kernels) -> None:
    """After their warm-up: `kernels` (the ones Python faces call) never compile again; a call with other
    argument types (an int where a float was compiled) converts to the compiled signature instead of
    stalling the loop for a compile, or raises TypeError when it cannot. A no-op when interpreted."""
    if not JIT_DISABLED:
        for compiled in kernels:
            compiled.disable_compile()


def kernel_constants(*values: float | bool) -> tuple[float | bool, ...]:
    """The values as a kernel's constant arguments: bools kept, every other number as a float, so a gain
    written as an integer (``k1 = 10`` in TOML) does not make numba compile a second, integer version."""
    return tuple(value if isinstance(value, bool) else float(value) for value in values)


_VELTKAMP = 134217729.0  # 2**27 + 1: splits a float into two 26-bit halves
_DBL_MIN = 2.2250738585072014e-308  # the smallest normal float


def _hypot(x: float, y: float) -> float:
    """√(x² + y²) correctly rounded in nearly every case: CPython's ``math.hypot`` algorithm (vector_norm,
    3.10–3.11: scaling by a power of two, exact squares by Veltkamp splitting, compensated sums, one
    Newton correction) step by step, so compiled and interpreted results are the same floats."""
    x = abs(x)
    y = abs(y)
    largest = 0.0  # the largest magnitude that is not NaN (an infinity wins over a NaN)
    if x > largest:
        largest = x
    if y > largest:
        largest = y
    if math.isinf(largest):
        return largest
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if largest == 0.0:
        return largest
    factor = 1.0
    exponent = math.frexp(largest)[1]
    if exponent < -1023:  # subnormal: 2**-exponent would overflow; scale up by 1/DBL_MIN first, as CPython does
        x /= _DBL_MIN
        y /= _DBL_MIN
        factor = _DBL_MIN
        exponent = math.frexp(largest / _DBL_MIN)[1]
    scale = math.ldexp(1.0, -exponent)
    total = 1.0
    frac = 0.0
    for v in (x, y):
        v *= scale
        t = v * _VELTKAMP
        hi = t - (t - v)
        lo = v - hi
        for a in (hi * hi, 2.0 * hi * lo, lo * lo):
            old = total
            total += a
            frac += (old - total) + a
    h = math.sqrt(total - 1.0 + frac)
    t = h * _VELTKAMP
    hi = t - (t - h)
    lo = h - hi
    for a in (-hi * hi, -2.0 * hi * lo, -lo * lo):
        old = total
        total += a
        frac += (old - total) + a
    return factor * ((h + (total - 1.0 + frac) / (2.0 * h)) / scale)


#: hypot(x, y): math.hypot itself when interpreted, its algorithm compiled otherwise (libm's hypot differs)
hypot = math.hypot if JIT_DISABLED else kernel(_hypot)

#: `surely_within`'s relative margin on r²: far above the rounding of x² + y² and r² (≈ 5 ulp)
_WITHIN = 1.0 - 1e-9


@kernel
def surely_within(x: float, y: float, r: float) -> bool:
    """True only when √(x² + y²) < r for certain, from the plain sum of squares: x² + y² < r² (1 − 1e-9) in
    floats, with r² (1 − 1e-9) a normal float (squares below it lose at most 2⁻¹⁰⁷⁵ each), puts the exact norm
    below r (1 − 5e-10), so `hypot(x, y)` < r too. False does not say it is not (nor for NaN, an overflowing
    square or a subnormal bound): ask `hypot` then. A test that costs ≈ 1 ns where the exact hypot costs
    ≈ 60 ns, for the decisions |(x, y)| ≤ r that are nearly always clear."""
    bound = r * r * _WITHIN
    return bound >= _DBL_MIN and x * x + y * y < bound


#: whether kernels ask `surely_within` before an exact hypot (``WITHIN_SHORTCUT and surely_within(…)``, a constant
#: numba folds): compiled, the test saves ≈ 60 ns a decision; interpreted, hypot is math.hypot (one C call,
#: ≈ 0.1 µs) and the test's own Python call (≈ 0.2 µs) would cost more than it saves. Same decisions either way.
WITHIN_SHORTCUT = not JIT_DISABLED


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
