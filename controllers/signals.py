"""Internal signals of a FOC controller, updated in place every step (for traces and telemetry)."""

from __future__ import annotations

import keyword
import math
from collections.abc import Callable, Sequence

#: the FOC signal contract, shared by both controllers (NaN where a signal does not apply)
SIGNAL_NAMES = (
    "omega_m_ref", "omega_m", "eta_1", "eta_2", "i_d", "i_q", "i_d_ref", "i_q_ref",
    "alpha_hat_1", "e_1", "w_1", "theta_hat_1", "theta_hat_2", "epsilon",
    "u_d", "u_q", "u_abs", "u_max", "sat_voltage", "sat_current",
)
#: beyond the contract: the disturbance observers' estimates, speed layer [rad/s²] and
#: current layer [A/s] (NaN when off or not applicable)
EXTRA_SIGNAL_NAMES = ("d_hat_1", "d_hat_2")
#: every signal of FocSignals, in the order of its `snapshot()` tuple
ALL_SIGNAL_NAMES = SIGNAL_NAMES + EXTRA_SIGNAL_NAMES


def attribute_reader(names: Sequence[str]) -> Callable[[object], tuple]:
    """read(obj) -> (obj.<names[0]>, obj.<names[1]>, ...): one tuple of attribute values.

    Generated as plain attribute loads, which the interpreter specialises to direct slot reads;
    right after a wake-up with cold caches that costs ≈ 1 µs for 22 names where
    `operator.attrgetter` (one generic lookup per name) costs ≈ 4 µs (docs/telemetry.md).
    """
    bad = [name for name in names if not name.isidentifier() or keyword.iskeyword(name)]
    if bad or not names:
        raise ValueError(f"attribute_reader needs one or more attribute names, got {list(names)!r}")
    source = f"def read(obj):\n    return ({', '.join(f'obj.{name}' for name in names)},)\n"
    namespace: dict = {}
    exec(compile(source, "<attribute_reader>", "exec"), namespace)  # noqa: S102 - identifiers checked above
    return namespace["read"]


class FocSignals:
    """Plain float attributes named by ALL_SIGNAL_NAMES, NaN until written.

    `snapshot()` is the one per-tick read: the tuple of every signal in ALL_SIGNAL_NAMES order,
    shared by the run's trace and the telemetry recorder.
    """

    __slots__ = ALL_SIGNAL_NAMES

    snapshot = attribute_reader(ALL_SIGNAL_NAMES)

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        for name in self.__slots__:
            setattr(self, name, math.nan)

    def write_loop(self, omega_m_ref: float, omega_m: float, eta_1: float, eta_2: float, i_d: float,
                   i_q: float, i_q_ref: float, u_d: float, u_q: float, sat_voltage: bool,
                   sat_current: bool) -> None:
        """The signals both controllers have: references, errors, currents, limited voltage, flags."""
        self.omega_m_ref = omega_m_ref
        self.omega_m = omega_m
        self.eta_1 = eta_1
        self.eta_2 = eta_2
        self.i_d = i_d
        self.i_q = i_q
        self.i_q_ref = i_q_ref
        self.u_d = u_d
        self.u_q = u_q
        self.u_abs = math.hypot(u_d, u_q)
        self.sat_voltage = 1.0 if sat_voltage else 0.0
        self.sat_current = 1.0 if sat_current else 0.0

    def as_dict(self) -> dict[str, float]:
        return {name: getattr(self, name) for name in self.__slots__}
