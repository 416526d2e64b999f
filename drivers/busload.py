"""Bus load the bench's traffic would put on a real CAN bus: classic, or CAN FD at a bit-rate pair.

Worst-case frame length with bit stuffing (Davis, Burns, Bril, Lukkien 2007, eq. 3), in bits including
the 3-bit interframe space, for a frame with n data bytes and a g-bit stuffable header (g = 34 for
11-bit IDs, 54 for 29-bit):

    C(n) = 8 n + g + 13 + floor((g + 8 n - 1) / 4)            e.g. 135 bits for 8 bytes, 11-bit ID

A CAN FD frame (ISO 11898-1:2015, 11-bit ID; `fd_frame_bits`) has an arbitration phase at the nominal
rate f_n and, with bit rate switch (BRS), a data phase at the data rate f_d:

    nominal N_n = 17 (SOF, ID, RRS, IDE, FDF, res, BRS) + floor(16 / 4) stuff bits
                  + 12 (ACK, ACK delimiter, EOF, interframe space)                     = 33 bits
    data    N_d = 5 (ESI, DLC) + 8 n + floor((21 + 8 n) / 4) - 4 dynamic stuff bits
                  + 4 (stuff count) + CRC (17 bits for n <= 16, else 21)
                  + ceil((4 + CRC) / 4) fixed stuff bits (6 or 7) + 1 (CRC delimiter)
    time  T(n) = N_n / f_n + N_d / f_d       (without BRS, every bit at f_n)

e.g. 12 bytes: N_d = 154, T = 33 µs + 30.8 µs at 1/5 Mbit/s. The dynamic stuff bits are Davis's worst
case over SOF..data, as many of them as can be (4) put in the slower arbitration phase.

Load = sum over flows of rate * T(n), T(n) = C(n) / bit rate for a classic frame. The traffic table comes from the DBC: messages with
BenchSend = "period" once per control period, the cyclic ones at 1 / GenMsgCycleTime, the event-driven
HOST_COMMAND at most at 1 / GenMsgDelayTime (its minimum spacing: the worst case budgeted).

BusLoadMeter measures instead of predicting: a node counts C(n) of every frame it sends or receives and
reads load = bits / bit rate / window for the frames seen over the last window (an FD frame counts
T(n) * nominal rate: the nominal bits that would take as long).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from drivers.protocol import Codec, Msg

DEFAULT_BITRATE = 1_000_000
#: the CAN FD data-phase rate assumed when none is given (`--bus-opt data_bitrate=…`): 1/5 Mbit/s is common
DEFAULT_DATA_BITRATE = 5_000_000
WARN_LOAD = 0.70
#: the data lengths a CAN FD frame can have (DLC 0..15); a frame of another length is padded to the next one
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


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

#: CAN FD fields of an 11-bit frame: SOF ID RRS IDE FDF res BRS (arbitration phase); ACK, its delimiter, EOF,
#: interframe space (back at the nominal rate); ESI and DLC (data phase, before the data)
_FD_ARBITRATION_BITS = 17
_FD_TAIL_BITS = 12
_FD_CONTROL_BITS = 5


def fd_frame_bits(n_bytes: int) -> tuple[int, int]:
    """(N_n, N_d) of the module docstring: the longest CAN FD frame with `n_bytes` data bytes (one of
    FD_LENGTHS), in bits at the nominal and at the data rate (with BRS; without, add them up)."""
    if n_bytes not in FD_LENGTHS:
        raise ValueError(f"a CAN FD frame carries one of {FD_LENGTHS} bytes, got {n_bytes}")
    arbitration_stuff = (_FD_ARBITRATION_BITS - 1) // 4
    dynamic = _FD_ARBITRATION_BITS + _FD_CONTROL_BITS + 8 * n_bytes
    crc = 17 if n_bytes <= 16 else 21
    fixed_stuff = -(-(4 + crc) // 4)
    nominal = _FD_ARBITRATION_BITS + arbitration_stuff + _FD_TAIL_BITS
    data = _FD_CONTROL_BITS + 8 * n_bytes + (dynamic - 1) // 4 - arbitration_stuff + 4 + crc + fixed_stuff + 1
    return nominal, data


def fd_length(n_bytes: int) -> int:
    """The CAN FD data length a frame of `n_bytes` bytes is sent with (padded to the next of FD_LENGTHS)."""
    for length in FD_LENGTHS:
        if length >= n_bytes:
            return length
    raise ValueError(f"a CAN FD frame carries at most 64 bytes, got {n_bytes}")


def frame_time_s(n_bytes: int, fd: bool = False, brs: bool = False, bitrate: int = DEFAULT_BITRATE,
                 data_bitrate: int = DEFAULT_DATA_BITRATE) -> float:
    """Worst-case time on the bus [s] of one frame: C(n) / bitrate (classic), T(n) of the module docstring (FD)."""
    if not fd:
        return frame_bits_worst_case(n_bytes) / bitrate
    nominal, data = fd_frame_bits(fd_length(n_bytes))
    return nominal / bitrate + data / (data_bitrate if brs else bitrate)


class BusLoadMeter:
    """Busy fraction of a `bitrate` bus from the frames a node saw: `count(dlc)` per classic frame (C(n) above),
    `count_frame(msg)` per python-can frame of either kind (an FD frame with BRS at `data_bitrate`: its T(n) in
    nominal bits, `fd_bits`), `update(window_s)` at the end of a window: load = bits counted in it / bitrate /
    window_s, the window being the wall time since the last update (`clock`) unless given (lockstep: simulated time)."""

    __slots__ = ("bitrate", "data_bitrate", "bits", "load", "fd_bits", "_clock", "_t_last", "_bits_last")

    def __init__(self, bitrate: int = DEFAULT_BITRATE, clock: Callable[[], float] = time.perf_counter,
                 data_bitrate: int = DEFAULT_DATA_BITRATE) -> None:
        self.bitrate = bitrate
        self.data_bitrate = data_bitrate
        #: per data length 0..64: an FD frame with BRS, in nominal bits (its time on the bus × bitrate)
        self.fd_bits = tuple(frame_time_s(n, True, True, bitrate, data_bitrate) * bitrate for n in range(65))
        self.bits = 0
        self.load = 0.0
        self._clock = clock
        self._t_last = clock()
        self._bits_last = 0

    def count(self, dlc: int) -> None:
        """One frame of `dlc` data bytes seen on the bus."""
        self.bits += FRAME_BITS[dlc]

    def count_frame(self, msg) -> None:
        """One python-can frame `msg` seen on the bus, classic or CAN FD (with BRS: the bench's FD frames)."""
        self.bits += self.fd_bits[len(msg.data)] if msg.is_fd else FRAME_BITS[len(msg.data)]

    def frame_bits(self, n_bytes: int, fd: bool) -> float:
        """What count_frame adds for a frame of `n_bytes` bytes (fd: CAN FD with BRS)."""
        return self.fd_bits[n_bytes] if fd else FRAME_BITS[n_bytes]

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
    """One periodic message stream: `rate_hz` frames per second of `dlc` bytes (`fd`: CAN FD, `brs`: bit rate
    switch)."""

    name: str
    dlc: int
    rate_hz: float
    fd: bool = False
    brs: bool = False

    @property
    def bits_per_s(self) -> float:
        """Classic frames: worst-case bits per second (an FD flow's depend on the rates: busy_s_per_s)."""
        if self.fd:
            raise ValueError(f"{self.name} is a CAN FD flow: its bits depend on the bit-rate pair (busy_s_per_s)")
        return self.rate_hz * frame_bits_worst_case(self.dlc)

    def busy_s_per_s(self, bitrate: int = DEFAULT_BITRATE, data_bitrate: int = DEFAULT_DATA_BITRATE) -> float:
        """Seconds of bus time per second: rate × frame_time_s."""
        return self.rate_hz * frame_time_s(self.dlc, self.fd, self.brs, bitrate, data_bitrate)


@dataclass(frozen=True)
class BusLoad:
    """Load (fraction of the bus's time) of a traffic table; `bits_per_s` in nominal bits (load × bitrate);
    `data_bitrate` is None on a classic bus; `warning` is set above WARN_LOAD."""

    load: float
    bits_per_s: float
    bitrate: int
    flows: tuple[Flow, ...]
    warning: str | None
    data_bitrate: int | None = None


def bench_traffic(control_period_s: float = 1e-3, codec: Codec | None = None, dc_link: bool = False) -> tuple[Flow, ...]:
    """Every bench message at its rate for a control period `control_period_s` [s] (codec: its profile, classic
    by default; Codec(fd=True) for the CAN FD one); DC_LINK only with `dc_link` (the plant sends it only where its
    u_dc is not constant)."""
    if not control_period_s > 0:
        raise ValueError(f"control period must be positive, got {control_period_s!r} s")
    codec = codec or Codec()
    flows = []
    for msg in Msg:
        if msg is Msg.DC_LINK and not dc_link:
            continue
        kind = codec.send_kind(msg)
        period_s = (control_period_s if kind == "period" else codec.min_spacing_s(msg) if kind == "event"
                    else codec.cycle_time_s(msg))
        flows.append(Flow(msg.name, codec.message(msg).length, 1.0 / period_s, codec.is_fd[msg], codec.brs[msg]))
    return tuple(flows)


def bus_load(flows: Iterable[Flow], bitrate: int = DEFAULT_BITRATE, data_bitrate: int | None = None) -> BusLoad:
    """Worst-case load of `flows` on a bus at `bitrate` [bit/s]; a CAN FD flow's data phase at `data_bitrate`
    (default DEFAULT_DATA_BITRATE)."""
    for name, rate in (("bit rate", bitrate), ("data bit rate", data_bitrate)):
        if rate is not None and rate <= 0:
            raise ValueError(f"{name} must be positive, got {rate!r}")
    flows = tuple(flows)
    fd = any(flow.fd for flow in flows)
    data_rate = (data_bitrate or DEFAULT_DATA_BITRATE) if fd else None
    load = sum(flow.busy_s_per_s(bitrate, data_rate or bitrate) for flow in flows)
    warning = None
    if load > WARN_LOAD:
        rates = f"{bitrate / 1e6:g}/{data_rate / 1e6:g} Mbit/s (CAN FD)" if fd else f"{bitrate / 1e6:g} Mbit/s"
        warning = (
            f"bus load {100 * load:.0f} % of {rates} exceeds {100 * WARN_LOAD:.0f} %: "
            "frames will queue and miss their period; lower the control rate or raise the bit rate"
            + ("" if fd else " (or use the CAN FD profile, --fd)")
        )
    return BusLoad(load, load * bitrate, bitrate, flows, warning, data_rate)


def check_bench_load(control_period_s: float, bitrate: int = DEFAULT_BITRATE) -> BusLoad:
    """bus_load of the bench traffic; issues a BusLoadWarning when it is too high."""
    result = bus_load(bench_traffic(control_period_s), bitrate)
    if result.warning:
        warnings.warn(result.warning, BusLoadWarning, stacklevel=2)
    return result
