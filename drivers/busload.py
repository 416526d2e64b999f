"""Bus load the bench's traffic would put on a real classic CAN bus.

Worst-case frame length with bit stuffing (Davis, Burns, Bril, Lukkien 2007, eq. 3), in bits including
the 3-bit interframe space, for a frame with n data bytes and a g-bit stuffable header (g = 34 for
11-bit IDs, 54 for 29-bit):

    C(n) = 8 n + g + 13 + floor((g + 8 n - 1) / 4)            e.g. 135 bits for 8 bytes, 11-bit ID

Load = sum over flows of rate * C(n) / bit rate. The traffic table comes from the DBC: messages with
BenchSend = "period" once per control period, the cyclic ones at 1 / GenMsgCycleTime, the event-driven
HOST_COMMAND at most at 1 / GenMsgDelayTime (its minimum spacing: the worst case budgeted).

BusLoadMeter measures instead of predicting: a node counts C(n) of every frame it sends or receives and
reads load = bits / bit rate / window for the frames seen over the last window.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from drivers.protocol import Codec, Msg

DEFAULT_BITRATE = 1_000_000
WARN_LOAD = 0.70


class BusLoadWarning(UserWarning):
    """The configured traffic would load the bus beyond WARN_LOAD."""


def frame_bits_worst_case(dlc: int, extended_id: bool = False) -> int:
    """C(n) above: longest possible classic data frame with `dlc` bytes, in bits, incl. interframe space."""
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN DLC must be 0..8, got {dlc}")
    header = 54 if extended_id else 34
    return 8 * dlc + header + 13 + (header + 8 * dlc - 1) // 4


#: C(n) of a classic 11-bit frame by DLC n = 0..8 (one lookup per frame on a node's hot path)
FRAME_BITS = tuple(frame_bits_worst_case(dlc) for dlc in range(9))


class BusLoadMeter:
    """Busy fraction of a `bitrate` bus from the frames a node saw: `count(dlc)` per frame (C(n) above),
    `update(window_s)` at the end of a window: load = bits counted in it / bitrate / window_s, the window
    being the wall time since the last update (`clock`) unless given (lockstep: simulated time)."""

    __slots__ = ("bitrate", "bits", "load", "_clock", "_t_last", "_bits_last")

    def __init__(self, bitrate: int = DEFAULT_BITRATE, clock: Callable[[], float] = time.perf_counter) -> None:
        self.bitrate = bitrate
        self.bits = 0
        self.load = 0.0
        self._clock = clock
        self._t_last = clock()
        self._bits_last = 0

    def count(self, dlc: int) -> None:
        """One frame of `dlc` data bytes seen on the bus."""
        self.bits += FRAME_BITS[dlc]

    def update(self, window_s: float | None = None) -> float:
        """Close the window (wall time since the last update, or `window_s`); the load over it."""
        now = self._clock()
        elapsed = now - self._t_last if window_s is None else window_s
        if elapsed > 0:
            self.load = (self.bits - self._bits_last) / self.bitrate / elapsed
        self._t_last = now
        self._bits_last = self.bits
        return self.load


@dataclass(frozen=True)
class Flow:
    """One periodic message stream: `rate_hz` frames per second of `dlc` bytes."""

    name: str
    dlc: int
    rate_hz: float

    @property
    def bits_per_s(self) -> float:
        return self.rate_hz * frame_bits_worst_case(self.dlc)


@dataclass(frozen=True)
class BusLoad:
    """Load (fraction of the bit rate) of a traffic table; `warning` is set above WARN_LOAD."""

    load: float
    bits_per_s: float
    bitrate: int
    flows: tuple[Flow, ...]
    warning: str | None


def bench_traffic(control_period_s: float = 1e-3, codec: Codec | None = None) -> tuple[Flow, ...]:
    """Every bench message at its rate for a control period `control_period_s` [s]."""
    if not control_period_s > 0:
        raise ValueError(f"control period must be positive, got {control_period_s!r} s")
    codec = codec or Codec()
    flows = []
    for msg in Msg:
        kind = codec.send_kind(msg)
        period_s = (control_period_s if kind == "period" else codec.min_spacing_s(msg) if kind == "event"
                    else codec.cycle_time_s(msg))
        flows.append(Flow(msg.name, codec.message(msg).length, 1.0 / period_s))
    return tuple(flows)


def bus_load(flows: Iterable[Flow], bitrate: int = DEFAULT_BITRATE) -> BusLoad:
    """Worst-case load of `flows` on a classic bus at `bitrate` [bit/s]."""
    if bitrate <= 0:
        raise ValueError(f"bit rate must be positive, got {bitrate!r}")
    flows = tuple(flows)
    bits_per_s = sum(flow.bits_per_s for flow in flows)
    load = bits_per_s / bitrate
    warning = None
    if load > WARN_LOAD:
        warning = (
            f"bus load {100 * load:.0f} % of {bitrate / 1e6:g} Mbit/s exceeds {100 * WARN_LOAD:.0f} %: "
            "frames will queue and miss their period; lower the control rate or raise the bit rate"
        )
    return BusLoad(load, bits_per_s, bitrate, flows, warning)


def check_bench_load(control_period_s: float, bitrate: int = DEFAULT_BITRATE) -> BusLoad:
    """bus_load of the bench traffic; issues a BusLoadWarning when it is too high."""
    result = bus_load(bench_traffic(control_period_s), bitrate)
    if result.warning:
        warnings.warn(result.warning, BusLoadWarning, stacklevel=2)
    return result
