"""The bench's CAN protocol: message IDs, enums and the codec built from drivers/pmsm_bench.dbc.

The DBC is the single source of truth for the wire format (layout, scaling, ranges, enums, rates);
docs/protocol.md explains each field. Frame IDs are 11-bit, ``node_id << 5 | cmd_id`` (ODrive
CAN-Simple style), so up to 64 benches share one bus; the DBC lists node 1's IDs, the default.

Final API (what nodes code against)::

    Msg (IntEnum, value = cmd id)      SENSORS, VOLTAGE, DC_LINK, PLANT_STATUS, CTRL_STATUS, HOST_COMMAND,
                                       HEARTBEAT_PLANT, HEARTBEAT_CTRL
    NodeState, Command, ControllerKind (IntEnum, = the DBC VAL_ tables), Fault (IntFlag, fault bits)
    frame_id(node_id, msg, fd=False) -> int
    FD_MESSAGES: {Msg: (DBC name, cmd id)}    the CAN FD profile's SENSORS_FD (12 bytes, full resolution), VOLTAGE_FD
    Codec(node_id=1, dbc_path=None, fd=False)
        .node_id, .fd, .ids: dict[Msg, int], .msg_of_id(frame_id) -> Msg | None
        .is_fd[msg], .brs[msg]                      sent as a CAN FD frame, with bit rate switch (fd: SENSORS, VOLTAGE)
        .encode_sensors(seq, i_a, i_b, theta_e, omega_m) -> bytes          8 bytes (fd: 12); seq is sent modulo 16
        .decode_sensors(data) -> (seq, i_a, i_b, theta_e, omega_m)          seq 0..15 is also the E2E counter
        .encode_voltage(seq_echo, u_alpha, u_beta, challenge=0) -> bytes    8 bytes; adds this codec's counter;
                                                   the CRC covers `challenge`, the answered SENSORS frame's CRC
        .decode_voltage(data) -> (seq_echo, counter, u_alpha, u_beta)   checks the CRC with
                                                   .voltage_challenges[seq_echo] (the receiving plant fills it)
        .encode_dc_link(u_dc) -> bytes, .decode_dc_link(data) -> (counter, u_dc)   DC_LINK (5 bytes, this
                                                   codec's counter), sent only where the plant's u_dc is not constant
        .sensors_challenge(data) -> int, .keep_challenge(data) -> seq, .sensors_seq(data) -> seq   SENSORS frame fields
        .crc_bits[msg]                              16 (SENSORS, VOLTAGE, HOST_COMMAND) or 8 (status, heartbeats)
        .encode(msg, signals: dict) -> bytes        any message; the codec adds crc and counter
        .encode_page(msg, page, values: dict) -> bytes   status pages: picks that page's signals from values
        .tx_counter(msg), .set_tx_counter(msg, counter)   the counter of the next `msg` frame (host commands)
        .decode(msg, data) -> dict                  all signals but crc (counter included), ints for enums
        .is_cyclic(msg), .cycle_time_s(msg), .min_spacing_s(msg), .page_signals(msg, page), .message(msg)
        (cantools Message)
    FrameError(kind, message, frame_id, signal)    kind in ERROR_KINDS; decoders raise only this
    CounterTracker(max_delta=8).check(counter) -> "ok" | "lost:N" | "repeated" | "stale" | "resync"
    FrameCounters                                   ok, lost and one count per ERROR_KINDS entry
    Receiver(codec, consumes).receive(frame_id, data) -> (Msg, values) | None
        classifies every frame into .counters (never raises): unknown/unconsumed ID, DLC, CRC, decode,
        range, then the rolling counter of every stream ("repeated"/"stale"/"resync" rejected as "counter");
        .alarm (E2E error window exceeded or a counter re-synchronised), .reject(kind), .command_counter()
        values is the decode_sensors/decode_voltage/decode_dc_link tuple for the per-period frames, the decode()
        dict otherwise.

Encoding raises FrameError("nan") for a non-finite value and FrameError("range") for one outside the
signal's range or enumeration; nothing is ever clipped. theta_e is wrapped into [0, 2*pi) (an angle).

cantools (and with it python-can) is imported when the DBC is first loaded, not with this module: the
enums and frame_id serve code that never touches a bus (the scenario loader, the offline engine).
"""

from __future__ import annotations

import array
import enum
import functools
import math
import operator
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from drivers import fastcodec
from drivers.e2e import COUNTER_MODULO, CounterTracker, crc_of, e2e_crc, protect
from drivers.frames import ERROR_KINDS, FrameCounters, FrameError
from drivers.errors import DbcError, NodeIdError

if TYPE_CHECKING:
    import cantools.database.can as cdb

__all__ = [
    "CMD_ID_BITS", "Codec", "Command", "ControllerKind", "CounterTracker", "DBC_NODE_ID", "DBC_PATH",
    "ERROR_KINDS", "ERROR_LIMIT", "ERROR_WINDOW", "FD_MESSAGES", "Fault", "FrameCounters", "FrameError", "Msg", "NODE_ID_MAX", "NodeState", "Receiver",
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
    DC_LINK = 0x06  # the measured DC-link voltage, per period where it is not constant (docs/protocol.md)
    PLANT_STATUS = 0x10
    CTRL_STATUS = 0x11
    HOST_COMMAND = 0x01
    HEARTBEAT_PLANT = 0x1E
    HEARTBEAT_CTRL = 0x1F


#: the CAN FD profile (`Codec(fd=True)`, `up --fd`): the per-period messages that are sent as CAN FD frames
#: with bit rate switch instead, each a DBC message of its own (name, cmd id), SENSORS at full resolution
FD_MESSAGES = {Msg.SENSORS: ("SENSORS_FD", 0x05), Msg.VOLTAGE: ("VOLTAGE_FD", 0x04)}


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
    E2E = 1 << 8  # too many rejected frames in the error window, or a counter re-synchronised while running
    OVERVOLTAGE = 1 << 9  # the DC link above its over-voltage trip ([plant.dc_link])
    UNDERVOLTAGE = 1 << 10  # the DC link below its under-voltage trip ([plant.dc_link])


def frame_id(node_id: int, msg: Msg, fd: bool = False) -> int:
    """11-bit CAN ID of `msg` for bench `node_id`: node_id << 5 | cmd_id (`fd`: the CAN FD profile's cmd id,
    FD_MESSAGES, where it has one)."""
    if not 0 <= node_id <= NODE_ID_MAX:
        raise NodeIdError("node_id", f"must be an integer in 0..{NODE_ID_MAX}, got {node_id!r}")
    return node_id << CMD_ID_BITS | (FD_MESSAGES[msg][1] if fd and msg in FD_MESSAGES else int(msg))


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
        if message.frame_id != expected_id or message.is_extended_frame or message.is_fd:
            raise DbcError(f"{path}: {msg.name} must be a classic frame with standard ID {expected_id:#05x}, has "
                           f"{message.frame_id:#x}{' (CAN FD)' if message.is_fd else ''}")
    for msg, (name, cmd_id) in FD_MESSAGES.items():
        try:
            message = db.get_message_by_name(name)
        except KeyError:
            raise DbcError(f"{path}: message {name} (the CAN FD profile's {msg.name}) is missing") from None
        expected_id = DBC_NODE_ID << CMD_ID_BITS | cmd_id
        if message.frame_id != expected_id or message.is_extended_frame or not message.is_fd:
            raise DbcError(f"{path}: {name} must be a CAN FD frame (VFrameFormat StandardCAN_FD) with standard ID "
                           f"{expected_id:#05x}, has {message.frame_id:#x}{'' if message.is_fd else ' (classic)'}")
    return db


_SENSORS_FIELDS = ("seq", "i_a", "i_b", "theta_e", "omega_m")
_VOLTAGE_FIELDS = ("seq_echo", "counter", "u_alpha", "u_beta")
_DC_LINK_FIELDS = ("counter", "u_dc")
_SEND_KINDS = ("period", "cyclic", "event")


class Codec:
    """Encoder/decoder of every bench message for one node ID, built from the DBC at start-up.

    SENSORS and VOLTAGE use straight-line code generated from the DBC (drivers.fastcodec), byte-identical
    to cantools; the other messages go through cantools with the E2E CRC and counter added here.
    Each Codec instance is one sender: it keeps one rolling counter per message it encodes.
    """

    def __init__(self, node_id: int = 1, dbc_path: str | None = None, fd: bool = False) -> None:
        from cantools.database import DecodeError

        self.node_id = node_id
        #: the CAN FD profile: SENSORS and VOLTAGE are the DBC's FD_MESSAGES, sent as FD frames (is_fd, brs)
        self.fd = fd
        self.ids: dict[Msg, int] = {msg: frame_id(node_id, msg, fd) for msg in Msg}
        self.db = load_database(str(dbc_path) if dbc_path else None)
        self._decode_error = DecodeError
        self._messages = {msg: self.db.get_message_by_name(FD_MESSAGES[msg][0] if fd and msg in FD_MESSAGES
                                                           else msg.name) for msg in Msg}
        #: per message: sent as a CAN FD frame, and with bit rate switch (the DBC's VFrameFormat and CANFD_BRS)
        self.is_fd = {msg: m.is_fd for msg, m in self._messages.items()}
        self.brs = {msg: m.is_fd and _brs(m) for msg, m in self._messages.items()}
        self._msg_of_id = {fid: msg for msg, fid in self.ids.items()}
        self._limits = {msg: {s.name: _Limit.of(s) for s in m.signals} for msg, m in self._messages.items()}
        self._required = {msg: _required_signals(m) for msg, m in self._messages.items()}
        self._tx_counters = [0] * (1 << CMD_ID_BITS)
        #: width of each message's E2E CRC [bits] (its `crc` signal in the DBC: 16 or 8)
        self.crc_bits = {msg: fastcodec.crc_width(m) for msg, m in self._messages.items()}
        sensors, voltage = self._messages[Msg.SENSORS], self._messages[Msg.VOLTAGE]
        self.encode_sensors = fastcodec.build_encoder(sensors, _SENSORS_FIELDS, self.ids[Msg.SENSORS])
        self.decode_sensors = fastcodec.build_decoder(sensors, _SENSORS_FIELDS, self.ids[Msg.SENSORS])
        self._sensors_crc_bytes = self.crc_bits[Msg.SENSORS] // 8
        self._seq_shift = sensors.get_signal_by_name("seq").start
        #: VOLTAGE challenges, indexed by seq_echo: the CRC of the SENSORS frame of that seq this node sent
        #: (the plant fills it in place through keep_challenge; drivers.fastcodec reads it at each decode_voltage)
        self.voltage_challenges = array.array("H", bytes(2 * COUNTER_MODULO))
        challenge_bits = self.crc_bits[Msg.SENSORS]
        self._encode_voltage = fastcodec.build_encoder(voltage, _VOLTAGE_FIELDS, self.ids[Msg.VOLTAGE],
                                                       challenge_width=challenge_bits)
        self.decode_voltage = fastcodec.build_decoder(voltage, _VOLTAGE_FIELDS, self.ids[Msg.VOLTAGE],
                                                      challenges=(self.voltage_challenges, "seq_echo", challenge_bits))
        dc_link = self._messages[Msg.DC_LINK]
        self._encode_dc_link = fastcodec.build_encoder(dc_link, _DC_LINK_FIELDS, self.ids[Msg.DC_LINK])
        self.decode_dc_link = fastcodec.build_decoder(dc_link, _DC_LINK_FIELDS, self.ids[Msg.DC_LINK])

    # -- hot frames ---------------------------------------------------------------------------------

    def encode_voltage(self, seq_echo: int, u_alpha: float, u_beta: float, challenge: int = 0) -> bytes:
        """VOLTAGE answering SENSORS `seq_echo`, with this codec's next VOLTAGE counter; raises FrameError.

        `challenge` is the CRC of the SENSORS frame answered (`sensors_challenge`): the CRC covers it, so
        the answer is bound to that very frame, not only to its seq modulo 16 (docs/protocol.md)."""
        counters = self._tx_counters
        counter = counters[Msg.VOLTAGE]
        data = self._encode_voltage(seq_echo, counter, u_alpha, u_beta, challenge)
        counters[Msg.VOLTAGE] = (counter + 1) % COUNTER_MODULO
        return data

    def encode_dc_link(self, u_dc: float) -> bytes:
        """DC_LINK with the measured DC-link voltage u_dc [V] and this codec's next DC_LINK counter; raises
        FrameError ("range" outside 0..1310.7 V, "nan")."""
        counters = self._tx_counters
        counter = counters[Msg.DC_LINK]
        data = self._encode_dc_link(counter, u_dc)
        counters[Msg.DC_LINK] = (counter + 1) % COUNTER_MODULO
        return data

    def sensors_challenge(self, data: bytes | bytearray) -> int:
        """The challenge an answer to SENSORS frame `data` must cover: that frame's CRC."""
        return int.from_bytes(data[:self._sensors_crc_bytes], "little")

    def sensors_seq(self, data: bytes | bytearray) -> int:
        """The seq field of SENSORS frame `data`, its CRC unchecked (grouping a log's frames by period)."""
        return (int.from_bytes(data, "little") >> self._seq_shift) % COUNTER_MODULO

    def keep_challenge(self, data: bytes | bytearray) -> int:
        """Record SENSORS frame `data`'s CRC as the challenge of its seq in `voltage_challenges` (what the
        CRC of the VOLTAGE answering it covers); returns that seq."""
        seq = self.sensors_seq(data)
        self.voltage_challenges[seq] = int.from_bytes(data[:self._sensors_crc_bytes], "little")
        return seq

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
        """Nominal period [s] from the DBC's GenMsgCycleTime (for "period" messages: at the default 1 ms control
        period). An event-sent message has none (ValueError: use min_spacing_s)."""
        cycle_ms = self._messages[msg].cycle_time
        if not cycle_ms:
            raise ValueError(f"{msg.name} is event-sent: it has no GenMsgCycleTime (its minimum spacing is "
                             f"GenMsgDelayTime: min_spacing_s)")
        return cycle_ms / 1000.0

    def min_spacing_s(self, msg: Msg) -> float:
        """The least time between two frames of an event-sent message [s]: the DBC's GenMsgDelayTime (Vector's
        attribute for GenMsgSendType "SpontaneousWithDelay"), the spacing budgeted for bus load."""
        attribute = self._messages[msg].dbc.attributes.get("GenMsgDelayTime")
        if attribute is None or not attribute.value:
            raise ValueError(f"{msg.name} has no GenMsgDelayTime in the DBC")
        return attribute.value / 1000.0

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
        return protect(self.ids[msg], raw, width=self.crc_bits[msg])

    def tx_counter(self, msg: Msg) -> int:
        """The counter the next `msg` frame of this codec carries."""
        return self._tx_counters[msg]

    def set_tx_counter(self, msg: Msg, counter: int) -> None:
        """The counter the next `msg` frame of this codec carries (a host continuing a node's HOST_COMMAND count)."""
        if not 0 <= counter < COUNTER_MODULO:
            raise ValueError(f"{msg.name} counter must be in 0..{COUNTER_MODULO - 1}, got {counter!r}")
        self._tx_counters[msg] = counter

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
        width = self.crc_bits[msg]
        if crc_of(data, width) != e2e_crc(fid, data, width=width):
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


def _brs(message: cdb.Message) -> bool:
    """An FD message's bit rate switch: its CANFD_BRS attribute (ENUM "0", "1"; Vector's default, "1", without one)."""
    attribute = message.dbc.attributes.get("CANFD_BRS")
    return attribute is None or attribute.definition.choices[attribute.value] == "1"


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


#: counter window per message: largest accepted delta (delta - 1 frames lost). Hot frames may lose a few
#: frames (the real-time watchdogs trip at 3 periods anyway); the 10-Hz heartbeats and 50-Hz status
#: pages one or two; HOST_COMMAND must continue the receiving node's own count (the host reads it from
#: the node's heartbeat, `command_counter`), with two commands of slack for a node that missed one.
MAX_DELTA = {Msg.SENSORS: 4, Msg.VOLTAGE: 4, Msg.DC_LINK: 4, Msg.PLANT_STATUS: 2, Msg.CTRL_STATUS: 2,
             Msg.HEARTBEAT_PLANT: 2, Msg.HEARTBEAT_CTRL: 2, Msg.HOST_COMMAND: 3}
#: E2E error window: a node whose last ERROR_WINDOW consumed frames hold ERROR_LIMIT rejections raises
#: `Receiver.alarm` (each node latches Fault.E2E on it while RUNNING): an intruder gets that many tries
ERROR_WINDOW = 64
ERROR_LIMIT = 8


class Receiver:
    """Classifies every data frame a node receives into `counters`; `receive` never raises.

    Only the messages in `consumes` are decoded; any other ID (another bench's, our own, garbage)
    counts as "unknown_id". Every consumed stream gets a CounterTracker (`trackers`) with its MAX_DELTA
    window; HOST_COMMAND's starts expecting counter 0. The last ERROR_WINDOW frames of consumed IDs are
    kept as ok/rejected (a repeated counter, a copy of the frame taken last, is counted but left out of
    the window: it can never be applied, and a lockstep hand-shake resends frames on purpose); `alarm` (a reason, or None) is set when ERROR_LIMIT of them were rejected or a
    stream's counter re-synchronised; the node reads and clears it once per period.
    """

    def __init__(self, codec: Codec, consumes: Iterable[Msg]) -> None:
        self.codec = codec
        self.counters = FrameCounters()
        consumes = tuple(consumes)
        self.trackers = {msg: CounterTracker(MAX_DELTA[msg], expect=0 if msg is Msg.HOST_COMMAND else None)
                         for msg in consumes}
        self.alarm: str | None = None
        self.window_errors = 0
        self._ring = bytearray(ERROR_WINDOW)
        self._slot = 0
        self._routes = {}
        for msg in consumes:
            if msg is Msg.SENSORS:
                decode, counter_of = codec.decode_sensors, _first
            elif msg is Msg.VOLTAGE:
                decode, counter_of = codec.decode_voltage, _second
            elif msg is Msg.DC_LINK:
                decode, counter_of = codec.decode_dc_link, _first
            else:
                decode, counter_of = functools.partial(codec.decode, msg), _counter_item
            self._routes[codec.ids[msg]] = (msg, decode, counter_of, self.trackers[msg])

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
            self._window(1)
            return None
        lost_before = tracker.lost
        verdict = tracker.check(counter_of(values))
        if verdict == "repeated" or verdict == "stale" or verdict == "resync":
            counters.count("counter")
            if verdict == "repeated":  # a copy of the frame taken last: harmless (a lockstep hand-shake resend)
                return None
            self._window(1)
            if verdict == "resync":
                self.alarm = f"{msg.name} counter re-synchronised (sender restarted, or frames replayed)"
            return None
        counters.lost += tracker.lost - lost_before
        counters.ok += 1
        self._window(0)
        return msg, values

    def reject(self, kind: str) -> None:
        """A frame receive() passed is rejected by the node (seq, range, plausibility): recount it as `kind`."""
        self.counters.ok -= 1
        self.counters.count(kind)
        self._ring[(self._slot - 1) % ERROR_WINDOW] = 1
        self._count_window()

    def _window(self, bad: int) -> None:
        slot = self._slot
        ring = self._ring
        if ring[slot] != bad:
            ring[slot] = bad
            self.window_errors += 1 if bad else -1
            if bad and self.window_errors >= ERROR_LIMIT:
                self.alarm = f"{self.window_errors} of the last {ERROR_WINDOW} frames received were rejected"
        self._slot = (slot + 1) % ERROR_WINDOW

    def _count_window(self) -> None:
        self.window_errors = sum(self._ring)
        if self.window_errors >= ERROR_LIMIT:
            self.alarm = f"{self.window_errors} of the last {ERROR_WINDOW} frames received were rejected"

    def command_counter(self) -> int:
        """The HOST_COMMAND counter this node accepts next (sent in its heartbeat for the host to use)."""
        tracker = self.trackers.get(Msg.HOST_COMMAND)
        return 0 if tracker is None else tracker.expected()


def _first(values: tuple) -> int:
    return values[0]


def _second(values: tuple) -> int:
    return values[1]


def _counter_item(values: dict) -> int:
    return values["counter"]
