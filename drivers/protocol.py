"""The bench's CAN protocol: message IDs, enums and the codec built from drivers/pmsm_bench.dbc.

The DBC is the single source of truth for the wire format (layout, scaling, ranges, enums, rates);
docs/protocol.md explains each field. Frame IDs are 11-bit, ``node_id << 5 | cmd_id`` (ODrive
CAN-Simple style), so up to 64 benches share one bus; the DBC lists node 1's IDs, the default.

Final API (what nodes code against)::

    Msg (IntEnum, value = cmd id)      SENSORS, VOLTAGE, PLANT_STATUS, CTRL_STATUS, HOST_COMMAND,
                                       HEARTBEAT_PLANT, HEARTBEAT_CTRL
    NodeState, Command, ControllerKind (IntEnum, = the DBC VAL_ tables), Fault (IntFlag, fault bits)
    frame_id(node_id, msg) -> int
    Codec(node_id=1, dbc_path=None)
        .node_id, .ids: dict[Msg, int], .msg_of_id(frame_id) -> Msg | None
        .encode_sensors(seq, i_a, i_b, theta_e, omega_m) -> bytes          8 bytes; seq is sent modulo 16
        .decode_sensors(data) -> (seq, i_a, i_b, theta_e, omega_m)          seq 0..15 is also the E2E counter
        .encode_voltage(seq_echo, u_alpha, u_beta) -> bytes                6 bytes; adds this codec's counter
        .decode_voltage(data) -> (seq_echo, counter, u_alpha, u_beta)
        .encode(msg, signals: dict) -> bytes        any message; the codec adds crc and counter
        .encode_page(msg, page, values: dict) -> bytes   status pages: picks that page's signals from values
        .decode(msg, data) -> dict                  all signals but crc (counter included), ints for enums
        .is_cyclic(msg), .cycle_time_s(msg), .page_signals(msg, page), .message(msg) (cantools Message)
    FrameError(kind, message, frame_id, signal)    kind in ERROR_KINDS; decoders raise only this
    CounterTracker(max_delta=8).check(counter) -> "ok" | "repeated" | "lost:N" | "stale"
    FrameCounters                                   ok, lost and one count per ERROR_KINDS entry
    Receiver(codec, consumes).receive(frame_id, data) -> (Msg, values) | None
        classifies every frame into .counters (never raises): unknown/unconsumed ID, DLC, CRC, decode,
        range, then the rolling counter of cyclic streams ("repeated"/"stale" rejected as "counter");
        values is the decode_sensors/decode_voltage tuple for the hot frames, the decode() dict otherwise.

Encoding raises FrameError("nan") for a non-finite value and FrameError("range") for one outside the
signal's range or enumeration; nothing is ever clipped. theta_e is wrapped into [0, 2*pi) (an angle).

cantools (and with it python-can) is imported when the DBC is first loaded, not with this module: the
enums and frame_id serve code that never touches a bus (the scenario loader, the offline engine).
"""

from __future__ import annotations

import enum
import functools
import math
import operator
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from drivers import fastcodec
from drivers.e2e import COUNTER_MODULO, CounterTracker, protect, e2e_crc
from drivers.frames import ERROR_KINDS, FrameCounters, FrameError
from drivers.errors import DbcError, NodeIdError

if TYPE_CHECKING:
    import cantools.database.can as cdb

__all__ = [
    "CMD_ID_BITS", "Codec", "Command", "ControllerKind", "CounterTracker", "DBC_NODE_ID", "DBC_PATH",
    "ERROR_KINDS", "Fault", "FrameCounters", "FrameError", "Msg", "NODE_ID_MAX", "NodeState", "Receiver",
    "frame_id", "load_database",
]

DBC_PATH = Path(__file__).with_name("pmsm_bench.dbc")
#: Node ID whose frame IDs the DBC lists (so `cantools decode` reads a default bench's candump directly).
DBC_NODE_ID = 1
CMD_ID_BITS = 5
NODE_ID_MAX = (1 << (11 - CMD_ID_BITS)) - 1


class Msg(enum.IntEnum):
    """Message kinds; the value is the 5-bit cmd id (frame ID = node_id << 5 | cmd id)."""

    SENSORS = 0x03
    VOLTAGE = 0x02
    PLANT_STATUS = 0x10
    CTRL_STATUS = 0x11
    HOST_COMMAND = 0x01
    HEARTBEAT_PLANT = 0x1E
    HEARTBEAT_CTRL = 0x1F


class NodeState(enum.IntEnum):
    """Node state machine, signal `state` of the status and heartbeat frames."""

    INIT = 0
    DISABLED = 1
    RUNNING = 2
    FAULT = 3
    STOPPED = 4


class Command(enum.IntEnum):
    """HOST_COMMAND.command."""

    ENABLE = 1
    DISABLE = 2
    CLEAR_FAULT = 3
    SET_SPEED = 4
    SELECT_CONTROLLER = 5


class ControllerKind(enum.IntEnum):
    """HOST_COMMAND.controller and CTRL_STATUS.controller."""

    BACKSTEPPING = 0
    CASCADE_PI = 1
    PLUGIN = 2  # a controller from a plug-in package (controllers/api.py); the report names which


class Fault(enum.IntFlag):
    """Bits of the 12-bit `faults` signal (both nodes; each sets the ones that apply to it)."""

    WATCHDOG = 1 << 0  # no valid command/measurement frame within the timeout
    OVERCURRENT = 1 << 1
    OVERSPEED = 1 << 2
    NONFINITE = 1 << 3  # model or controller produced NaN/inf
    RANGE = 1 << 4  # a value could not be put on the bus
    DEADLINE = 1 << 5  # too many missed control deadlines
    PEER = 1 << 6  # the other node reports a fault or its heartbeat stopped
    BUS = 1 << 7  # bus-off / error-passive


def frame_id(node_id: int, msg: Msg) -> int:
    """11-bit CAN ID of `msg` for bench `node_id`: node_id << 5 | cmd_id."""
    if not 0 <= node_id <= NODE_ID_MAX:
        raise NodeIdError("node_id", f"must be an integer in 0..{NODE_ID_MAX}, got {node_id!r}")
    return node_id << CMD_ID_BITS | int(msg)


@functools.lru_cache(maxsize=4)
def load_database(dbc_path: str | None = None) -> cdb.Database:
    """The parsed DBC (cached per path); a DbcError naming the file if it cannot be read."""
    import cantools

    path = Path(dbc_path) if dbc_path else DBC_PATH
    try:
        db = cantools.database.load_file(str(path), database_format="dbc", strict=True)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError, ValueError) as exc:
        raise DbcError(f"cannot load the protocol DBC {path}: {exc}") from exc
    for msg in Msg:
        expected_id = DBC_NODE_ID << CMD_ID_BITS | msg
        try:
            message = db.get_message_by_name(msg.name)
        except KeyError:
            raise DbcError(f"{path}: message {msg.name} is missing") from None
        if message.frame_id != expected_id or message.is_extended_frame:
            raise DbcError(f"{path}: {msg.name} must have standard ID {expected_id:#05x}, has {message.frame_id:#x}")
    return db


_SENSORS_FIELDS = ("seq", "i_a", "i_b", "theta_e", "omega_m")
_VOLTAGE_FIELDS = ("seq_echo", "counter", "u_alpha", "u_beta")
_SEND_KINDS = ("period", "cyclic", "event")


class Codec:
    """Encoder/decoder of every bench message for one node ID, built from the DBC at start-up.

    SENSORS and VOLTAGE use straight-line code generated from the DBC (drivers.fastcodec), byte-identical
    to cantools; the other messages go through cantools with the E2E CRC and counter added here.
    Each Codec instance is one sender: it keeps one rolling counter per message it encodes.
    """

    def __init__(self, node_id: int = 1, dbc_path: str | None = None) -> None:
        from cantools.database import DecodeError

        self.node_id = node_id
        self.ids: dict[Msg, int] = {msg: frame_id(node_id, msg) for msg in Msg}
        self.db = load_database(str(dbc_path) if dbc_path else None)
        self._decode_error = DecodeError
        self._messages = {msg: self.db.get_message_by_name(msg.name) for msg in Msg}
        self._msg_of_id = {fid: msg for msg, fid in self.ids.items()}
        self._limits = {msg: {s.name: _Limit.of(s) for s in m.signals} for msg, m in self._messages.items()}
        self._required = {msg: _required_signals(m) for msg, m in self._messages.items()}
        self._tx_counters = [0] * (1 << CMD_ID_BITS)
        sensors, voltage = self._messages[Msg.SENSORS], self._messages[Msg.VOLTAGE]
        self.encode_sensors = fastcodec.build_encoder(sensors, _SENSORS_FIELDS, self.ids[Msg.SENSORS])
        self.decode_sensors = fastcodec.build_decoder(sensors, _SENSORS_FIELDS, self.ids[Msg.SENSORS])
        self._encode_voltage = fastcodec.build_encoder(voltage, _VOLTAGE_FIELDS, self.ids[Msg.VOLTAGE])
        self.decode_voltage = fastcodec.build_decoder(voltage, _VOLTAGE_FIELDS, self.ids[Msg.VOLTAGE])

    # -- hot frames ---------------------------------------------------------------------------------

    def encode_voltage(self, seq_echo: int, u_alpha: float, u_beta: float) -> bytes:
        """VOLTAGE answering SENSORS `seq_echo`, with this codec's next VOLTAGE counter; raises FrameError."""
        counters = self._tx_counters
        counter = counters[Msg.VOLTAGE]
        data = self._encode_voltage(seq_echo, counter, u_alpha, u_beta)
        counters[Msg.VOLTAGE] = (counter + 1) % COUNTER_MODULO
        return data

    # encode_sensors(seq, i_a, i_b, theta_e, omega_m) -> bytes (SENSORS for period `seq`, sent modulo 16: it is
    # also the frame's E2E counter; raises FrameError), decode_sensors(data) -> (seq, i_a, i_b, theta_e, omega_m)
    # and decode_voltage(data) -> (seq_echo, counter, u_alpha, u_beta) are the generated functions themselves.

    # -- any frame --------------------------------------------------------------------------------

    def msg_of_id(self, frame_id: int) -> Msg | None:
        """The message kind of a frame ID of this node, or None."""
        return self._msg_of_id.get(frame_id)

    def message(self, msg: Msg) -> cdb.Message:
        """The cantools Message of `msg`."""
        return self._messages[msg]

    def counter_signal(self, msg: Msg) -> str:
        """Name of the signal holding the E2E counter ("seq" in SENSORS, "counter" elsewhere)."""
        return "seq" if msg is Msg.SENSORS else "counter"

    def send_kind(self, msg: Msg) -> str:
        """"period" (once per control period), "cyclic" (GenMsgCycleTime) or "event" (DBC attribute BenchSend)."""
        attribute = self._messages[msg].dbc.attributes.get("BenchSend")
        return _SEND_KINDS[attribute.value] if attribute is not None else "cyclic"

    def is_cyclic(self, msg: Msg) -> bool:
        """True for messages whose counter a receiver checks (all but the event-driven HOST_COMMAND)."""
        return self.send_kind(msg) != "event"

    def cycle_time_s(self, msg: Msg) -> float:
        """Nominal period [s] from the DBC (for "period" messages: at the default 1 ms control period;
        for "event" messages: the minimum spacing budgeted for bus load)."""
        return self._messages[msg].cycle_time / 1000.0

    def signal_range(self, msg: Msg, name: str) -> tuple[float, float]:
        """(minimum, maximum) a signal of `msg` can carry, from the DBC."""
        signal = self._messages[msg].get_signal_by_name(name)
        return signal.minimum, signal.maximum

    def page_signals(self, msg: Msg, page: int) -> tuple[str, ...]:
        """Signals carried by page `page` of a multiplexed status message (without crc/counter/page)."""
        message = self._messages[msg]
        names = tuple(s.name for s in message.signals if s.multiplexer_ids and page in s.multiplexer_ids)
        if not names:
            raise ValueError(f"{msg.name} has no page {page}")
        return names

    def encode(self, msg: Msg, signals: Mapping[str, float]) -> bytes:
        """Any message through cantools; the codec sets crc and counter (SENSORS: `seq`, taken modulo 16).

        Raises FrameError("nan"/"range") for bad values, ValueError for missing or unknown signal names.
        """
        counter_name = self.counter_signal(msg)
        if "crc" in signals or (counter_name == "counter" and "counter" in signals):
            raise ValueError(f"{msg.name}: crc and counter are set by the codec, do not pass them")
        data = dict(signals)
        if counter_name == "counter":
            data["counter"] = self._tx_counters[msg]
        else:
            data["seq"] = operator.index(data["seq"]) % COUNTER_MODULO
        data["crc"] = 0
        limits = self._limits[msg]
        for name, value in data.items():
            limit = limits.get(name)
            if limit is None:
                raise ValueError(f"{self._where(msg)} has no signal {name!r}")
            limit.check(self, msg, name, value)
        required = self._required[msg].get(data.get("page"))
        if required is None:
            raise ValueError(f"{self._where(msg)} is multiplexed: give its 'page' (or use encode_page)")
        if data.keys() != required:
            missing, extra = sorted(required - data.keys()), sorted(data.keys() - required)
            raise ValueError(f"{self._where(msg)}: missing signals {missing}, not on this page {extra}")
        raw = self._messages[msg].encode(data, strict=False)
        self._tx_counters[msg] = (self._tx_counters[msg] + 1) % COUNTER_MODULO
        return protect(self.ids[msg], raw)

    def encode_page(self, msg: Msg, page: int, values: Mapping[str, float]) -> bytes:
        """encode() of page `page` of a status message, taking that page's signals from `values`."""
        names = self.page_signals(msg, page)
        missing = [name for name in names if name not in values]
        if missing:
            raise ValueError(f"{msg.name} page {page}: missing signals {missing}")
        return self.encode(msg, {"page": page, **{name: values[name] for name in names}})

    def decode(self, msg: Msg, data: bytes | bytearray) -> dict[str, float]:
        """All signals of a `msg` frame but crc; raises FrameError("dlc"/"crc"/"decode"/"range")."""
        message = self._messages[msg]
        fid = self.ids[msg]
        if len(data) != message.length:
            raise FrameError("dlc", f"{self._where(msg)}: DLC {len(data)}, expected {message.length}", fid)
        if data[0] != e2e_crc(fid, data):
            raise FrameError("crc", f"{self._where(msg)}: CRC mismatch", fid)
        try:
            values = message.decode(bytes(data), decode_choices=False)
        except self._decode_error as exc:
            raise FrameError("decode", f"{self._where(msg)}: {exc}", fid) from None
        del values["crc"]
        limits = self._limits[msg]
        for name, value in values.items():
            if not limits[name].allows(value):
                raise FrameError("range", f"{self._where(msg)}: {name} = {value} not allowed", fid, name)
        return values

    def _where(self, msg: Msg) -> str:
        return f"{msg.name} (ID {self.ids[msg]:#05x})"


@dataclass(frozen=True)
class _Limit:
    """What a signal accepts: [minimum, maximum] (plus cantools' 1e-6 LSB tolerance when encoding), and
    only the VAL_ table's values when it has one."""

    minimum: float
    maximum: float
    tolerance: float
    choices: frozenset[int] | None
    unit: str

    @classmethod
    def of(cls, signal: cdb.Signal) -> _Limit:
        choices = frozenset(int(v) for v in signal.choices) if signal.choices else None
        return cls(signal.minimum, signal.maximum, abs(signal.scale) * 1e-6, choices, signal.unit or "")

    def allows(self, value: float) -> bool:
        return self.minimum <= value <= self.maximum and (self.choices is None or value in self.choices)

    def check(self, codec: Codec, msg: Msg, name: str, value: float) -> None:
        """Raise FrameError("nan"/"range") for a bad value, TypeError for a non-number."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise TypeError(f"{msg.name}.{name}: expected a number, got {value!r}")
        if self.minimum - self.tolerance <= value <= self.maximum + self.tolerance and (
            self.choices is None or value in self.choices
        ):
            return
        where, fid = f"{codec._where(msg)} signal {name}", codec.ids[msg]
        if not math.isfinite(value):
            raise FrameError("nan", f"{where}: non-finite value {value!r}", fid, name)
        if self.choices is not None and self.minimum <= value <= self.maximum:
            raise FrameError("range", f"{where}: {value!r} is not one of {sorted(self.choices)}", fid, name)
        unit = f" {self.unit}" if self.unit else ""
        raise FrameError("range", f"{where}: {value!r}{unit} outside [{self.minimum}, {self.maximum}]", fid, name)


def _required_signals(message: cdb.Message) -> dict[int | None, frozenset[str]]:
    """Signal names a frame must carry, per page (key None for a message without pages)."""
    always = frozenset(s.name for s in message.signals if not s.multiplexer_ids)
    pages = {page for s in message.signals for page in (s.multiplexer_ids or ())}
    if not pages:
        return {None: always}
    return {
        page: always | {s.name for s in message.signals if s.multiplexer_ids and page in s.multiplexer_ids}
        for page in pages
    }


class Receiver:
    """Classifies every data frame a node receives into `counters`; `receive` never raises.

    Only the messages in `consumes` are decoded; any other ID (another bench's, our own, garbage)
    counts as "unknown_id". Cyclic streams get a CounterTracker each (`trackers`).
    """

    def __init__(self, codec: Codec, consumes: Iterable[Msg], max_delta: int = 8) -> None:
        self.codec = codec
        self.counters = FrameCounters()
        consumes = tuple(consumes)
        self.trackers = {msg: CounterTracker(max_delta) for msg in consumes if codec.is_cyclic(msg)}
        self._routes = {}
        for msg in consumes:
            if msg is Msg.SENSORS:
                decode, counter_of = codec.decode_sensors, _first
            elif msg is Msg.VOLTAGE:
                decode, counter_of = codec.decode_voltage, _second
            else:
                decode, counter_of = functools.partial(codec.decode, msg), _counter_item
            self._routes[codec.ids[msg]] = (msg, decode, counter_of, self.trackers.get(msg))

    def receive(self, frame_id: int, data: bytes | bytearray) -> tuple[Msg, tuple | dict] | None:
        """(msg, values) for a valid, fresh frame; None (and one count in `counters`) otherwise."""
        counters = self.counters
        route = self._routes.get(frame_id)
        if route is None:
            counters.count("unknown_id")
            return None
        msg, decode, counter_of, tracker = route
        try:
            values = decode(data)
        except FrameError as exc:
            counters.count(exc.kind)
            return None
        if tracker is not None:
            lost_before = tracker.lost
            verdict = tracker.check(counter_of(values))
            if verdict == "repeated" or verdict == "stale":
                counters.count("counter")
                return None
            counters.lost += tracker.lost - lost_before
        counters.ok += 1
        return msg, values


def _first(values: tuple) -> int:
    return values[0]


def _second(values: tuple) -> int:
    return values[1]


def _counter_item(values: dict) -> int:
    return values["counter"]
