"""Straight-line struct-free encoders/decoders for the per-period frames, generated from the DBC.

At start-up `build_encoder`/`build_decoder` read the cantools `Message` (bit positions, lengths, signedness,
scale, offset) and compile one Python function per direction with every constant inlined, so one call
costs well under a microsecond instead of cantools' several (see bench/codec.py).

Semantics are cantools' so the bytes are identical (tests/drivers/test_protocol_codec.py proves it):
    raw = round((value - offset) / scale)         (Python's round: ties to even, as cantools)
    value = raw * scale + offset                  (decode)
Deliberate additions, all documented in docs/protocol.md:
- integer signals (scale 1, offset 0: sequence numbers, counters) must be integers (numpy ones too;
  a float raises TypeError) and are taken modulo 2**length;
- signals with the DBC attribute Wrap = 1 (theta_e) are reduced modulo their period 2**length * scale
  before rounding, and the rounded raw value modulo 2**length (an angle just below 2*pi rounds to 0);
- a value whose raw integer does not fit raises FrameError("range"), a non-finite one FrameError("nan");
  cantools with strict=True rejects a superset (it also rejects values up to half an LSB beyond the
  DBC maximum), so for every value cantools accepts, both produce the same bytes;
- the first 1 or 2 bytes (the width of the DBC's `crc` signal) are the E2E CRC over the data ID, the
  challenge if any, and the bytes after it (drivers.e2e).
Only Intel (little-endian) integer signals spanning their full raw range are supported; anything else
in a hot frame is rejected at build time, so a DBC edit cannot silently desynchronise the two paths.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from drivers.e2e import CRC8_TABLE, CRC16_TABLE, CRC_WIDTHS, data_id_crc
from drivers.frames import FrameError

if TYPE_CHECKING:
    import cantools.database.can as cdb


@dataclass(frozen=True)
class Field:
    """One signal's wire layout: raw = bits [shift, shift + length) of the little-endian frame integer."""

    name: str
    shift: int
    length: int
    signed: bool
    scale: float
    offset: float
    integer: bool
    wrap: bool
    minimum: float
    maximum: float
    unit: str

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1

    @property
    def raw_min(self) -> int:
        return -(1 << (self.length - 1)) if self.signed else 0

    @property
    def raw_max(self) -> int:
        return (1 << (self.length - 1)) - 1 if self.signed else self.mask


def field_of(message: cdb.Message, name: str) -> Field:
    """The Field of signal `name`, rejecting layouts the fast path does not reproduce."""
    signal = message.get_signal_by_name(name)
    where = f"{message.name}.{name}"
    if signal.byte_order != "little_endian" or signal.is_float:
        raise ValueError(f"{where}: fast codec supports little-endian integer signals only")
    wrap_attribute = signal.dbc.attributes.get("Wrap") if signal.dbc else None
    field = Field(
        name=name,
        shift=signal.start,
        length=signal.length,
        signed=signal.is_signed,
        scale=signal.scale,
        offset=signal.offset,
        integer=isinstance(signal.scale, int) and signal.scale == 1 and signal.offset == 0,
        wrap=bool(wrap_attribute and wrap_attribute.value),
        minimum=signal.minimum,
        maximum=signal.maximum,
        unit=signal.unit or "",
    )
    full_range = (field.raw_min * field.scale + field.offset, field.raw_max * field.scale + field.offset)
    if not (math.isclose(field.minimum, full_range[0]) and math.isclose(field.maximum, full_range[1])):
        raise ValueError(f"{where}: DBC range [{field.minimum}, {field.maximum}] must be the full raw range {full_range}")
    return field


def _raw_expression(field: Field) -> str:
    """Python expression for the raw integer of `field` from the argument of the same name."""
    if field.integer:
        return f"index({field.name}) & {field.mask}"
    value = field.name if field.offset == 0 else f"({field.name} - {field.offset!r})"
    if field.wrap:
        period = (field.mask + 1) * field.scale
        return f"round(({value} % {period!r}) / {field.scale!r}) & {field.mask}"
    return f"round({value} / {field.scale!r})"


def crc_width(message: cdb.Message) -> int:
    """Width of the message's E2E CRC [bits]: the length of its `crc` signal, bits 0.. of the frame."""
    signal = message.get_signal_by_name("crc")
    if signal.start != 0 or signal.length not in CRC_WIDTHS or signal.byte_order != "little_endian":
        raise ValueError(f"{message.name}.crc must be a little-endian {' or '.join(map(str, CRC_WIDTHS))}-bit "
                         f"signal at bit 0, is {signal.length} bits at {signal.start}")
    return signal.length


def _crc_step(width: int, byte: str) -> str:
    """One table step of the CRC register `c` over the byte expression `byte`."""
    if width == 8:
        return f"    c = T[c ^ {byte}]"
    return f"    c = (c << 8 & 0xFF00) ^ T[(c >> 8) ^ {byte}]"


def _crc_lines(width: int, length: int, frame_id: int, challenge: str | None, challenge_width: int) -> list[str]:
    """Statements leaving in `c` the E2E CRC over the data ID, the challenge (an expression, or None) and
    the frame bytes b{width/8}..b{length-1}."""
    lines = [f"    c = {data_id_crc(frame_id, width)}"]
    if challenge is not None:
        lines += [_crc_step(width, f"({challenge} >> {8 * i} & 0xFF)") for i in range(challenge_width // 8)]
    return lines + [_crc_step(width, f"b{i}") for i in range(width // 8, length)]


def _diagnoser(message: cdb.Message, frame_id: int, fields: Sequence[Field]) -> Callable[..., FrameError]:
    """A function that names the first field whose value is non-finite or out of range."""

    def diagnose(*values: float) -> FrameError:
        for field, value in zip(fields, values):
            if field.integer:
                continue
            where = f"{message.name} (ID {frame_id:#05x}) signal {field.name}"
            if not math.isfinite(value):
                return FrameError("nan", f"{where}: non-finite value {value!r}", frame_id, field.name)
            if not field.wrap and not field.raw_min <= round((value - field.offset) / field.scale) <= field.raw_max:
                return FrameError(
                    "range",
                    f"{where}: {value!r} {field.unit} outside [{field.minimum}, {field.maximum}]",
                    frame_id,
                    field.name,
                )
        return FrameError("range", f"{message.name} (ID {frame_id:#05x}): values {values!r} not encodable", frame_id)

    return diagnose


_TABLES = {8: CRC8_TABLE, 16: CRC16_TABLE}


def _compile(source: str, name: str, namespace: dict) -> Callable:
    code = compile(source, f"<fastcodec {name}>", "exec")
    exec(code, namespace)  # noqa: S102 - source generated above from DBC numbers only
    return namespace[name]


def build_encoder(message: cdb.Message, names: Sequence[str], frame_id: int,
                  challenge_width: int = 0) -> Callable[..., bytes]:
    """encode(*values in `names` order) -> frame bytes with CRC; every non-CRC signal must be named once.

    With `challenge_width` (8 or 16), encode takes one more argument, the challenge c of that many bits,
    and the CRC runs over the data ID, then c (little-endian), then the bytes after the CRC (c itself is
    not sent: the receiver knows it)."""
    fields = [field_of(message, name) for name in names]
    _require_all_but_crc(message, names)
    width, length = crc_width(message), message.length
    checks = " and ".join(
        f"{f.raw_min} <= r_{f.name} <= {f.raw_max}" for f in fields if not (f.integer or f.wrap)
    ) or "True"
    arguments = [*names, "challenge"] if challenge_width else list(names)
    header = ", ".join("_" for _ in range(width // 8))
    lines = [f"def encode({', '.join(arguments)}):", "    try:"]
    lines += [f"        r_{f.name} = {_raw_expression(f)}" for f in fields]
    lines += [
        "    except (ValueError, OverflowError):",
        f"        raise diagnose({', '.join(names)}) from None",
        f"    if not ({checks}):",
        f"        raise diagnose({', '.join(names)})",
        "    w = " + " | ".join(f"(r_{f.name} & {f.mask}) << {f.shift}" for f in fields),
        f"    {header}, {', '.join(f'b{i}' for i in range(width // 8, length))} = w.to_bytes({length}, 'little')",
        *_crc_lines(width, length, frame_id, "challenge" if challenge_width else None, challenge_width),
        f"    return (w | c).to_bytes({length}, 'little')",
    ]
    namespace = {"T": _TABLES[width], "index": operator.index, "diagnose": _diagnoser(message, frame_id, fields)}
    return _compile("\n".join(lines), "encode", namespace)


def build_decoder(message: cdb.Message, names: Sequence[str], frame_id: int,
                  challenges: tuple[Sequence[int], str, int] | None = None) -> Callable[[bytes], tuple]:
    """decode(data) -> tuple of values in `names` order; raises FrameError("dlc"/"crc").

    With `challenges` = (table, field, width), the CRC is checked with the width-bit challenge
    table[value of `field`] (build_encoder's `challenge_width`); the table is read at each call, so its
    owner updates it in place."""
    fields = [field_of(message, name) for name in names]
    _require_all_but_crc(message, names)
    width, length = crc_width(message), message.length
    challenge, challenge_width = None, 0
    if challenges is not None:
        index = field_of(message, challenges[1])
        challenge, challenge_width = f"C[(w >> {index.shift}) & {index.mask}]", challenges[2]
    sent = " | ".join(f"b{i} << {8 * i}" if i else "b0" for i in range(width // 8))
    lines = [
        "def decode(data):",
        f"    if len(data) != {length}:",
        f"        raise FrameError('dlc', f'{message.name} (ID {frame_id:#05x}): DLC {{len(data)}}, expected {length}', {frame_id})",
        f"    {', '.join(f'b{i}' for i in range(length))} = data",
        "    w = int.from_bytes(data, 'little')",
        *_crc_lines(width, length, frame_id, challenge, challenge_width),
        f"    if c != {sent}:",
        f"        raise FrameError('crc', f'{message.name} (ID {frame_id:#05x}): CRC mismatch', {frame_id})",
    ]
    for f in fields:
        raw = f"((w >> {f.shift}) & {f.mask})"
        if f.signed:
            lines.append(f"    r = {raw}")
            raw = f"(r - {f.mask + 1} if r & {1 << (f.length - 1)} else r)"
        if f.integer:
            lines.append(f"    {f.name} = {raw}")
        else:
            offset = "" if f.offset == 0 else f" + {f.offset!r}"
            lines.append(f"    {f.name} = {raw} * {f.scale!r}{offset}")
    lines.append(f"    return ({', '.join(names)},)")
    namespace = {"T": _TABLES[width], "FrameError": FrameError,
                 "C": challenges[0] if challenges is not None else None}
    return _compile("\n".join(lines), "decode", namespace)


def _require_all_but_crc(message: cdb.Message, names: Sequence[str]) -> None:
    expected = {s.name for s in message.signals} - {"crc"}
    if set(names) != expected or len(names) != len(expected):
        raise ValueError(f"{message.name}: fast codec needs exactly the signals {sorted(expected)}, got {list(names)}")
