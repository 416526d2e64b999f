"""End-to-end protection in the style of AUTOSAR E2E profiles 1 and 5: a data ID in the CRC, rolling counters.

Two CRCs, chosen per message by the width of its `crc` signal in the DBC:

- CRC-16/CCITT-FALSE (profile 5's): polynomial x^16 + x^12 + x^5 + 1 (0x1021), MSB first, not
  reflected, start value 0xFFFF, no final XOR; check value 0x29B1 for "123456789". The safety-relevant
  frames (SENSORS, VOLTAGE, HOST_COMMAND) carry it in bytes 0..1 (little-endian, as profile 5), the
  4-bit counter in the low nibble of byte 2. Profile 5 runs the CRC over the payload and then the data
  ID; here the data ID goes first, so the register after it is one constant per frame ID, and a frame
  whose payload is that of another ID still fails (the two CRCs differ by the CRC of a non-zero 16-bit
  ID difference, which x^16 + ... never divides).
- CRC-8 SAE J1850 (profile 1's): polynomial x^8 + x^4 + x^3 + x^2 + 1 (0x1D), MSB first, start value
  0x00 and final XOR 0x00 (plain J1850 uses 0xFF/0xFF; profile 1 cancels both), in byte 0, the counter
  in the low nibble of byte 1: the status pages and heartbeats, whose 8 bytes are full.

Both run over the 16-bit data ID (low byte, then high byte: profile 1's DATAID_BOTH), then the
challenge if the message has one (little-endian, as many bytes as it is wide), then the frame's bytes
after the CRC. VOLTAGE's challenge is the CRC of the SENSORS frame it answers, which binds each answer
to that very frame (a copy of an answer to another period, or from another run, fails its CRC).

Counter: each sender increments its own counter modulo 16 per frame of a message (profile 1 stops at
14; the full nibble is used here). The receiver classifies the difference to the last counter it saw.
"""

from __future__ import annotations

POLY_J1850 = 0x1D
POLY_CCITT = 0x1021
#: CRC-16/CCITT-FALSE start value (profile 5); CRC-8 of profile 1 starts at 0
CRC16_START = 0xFFFF
#: the CRC widths a message's `crc` signal may have [bits]
CRC_WIDTHS = (8, 16)
COUNTER_MODULO = 16


def _crc8_table(poly: int) -> bytes:
    """table[b] = CRC-8 register after shifting byte b through a zero register."""
    table = bytearray(256)
    for byte in range(256):
        reg = byte
        for _ in range(8):
            reg = ((reg << 1) ^ poly) & 0xFF if reg & 0x80 else (reg << 1) & 0xFF
        table[byte] = reg
    return bytes(table)


def _crc16_table(poly: int) -> tuple[int, ...]:
    """table[b] = CRC-16 register after shifting b << 8 through a zero register (MSB first)."""
    table = []
    for byte in range(256):
        reg = byte << 8
        for _ in range(8):
            reg = ((reg << 1) ^ poly) & 0xFFFF if reg & 0x8000 else (reg << 1) & 0xFFFF
        table.append(reg)
    return tuple(table)


CRC8_TABLE = _crc8_table(POLY_J1850)
CRC16_TABLE = _crc16_table(POLY_CCITT)


def crc8_j1850(data: bytes | bytearray, crc: int = 0x00) -> int:
    """CRC-8 (poly 0x1D) of `data` continuing from register value `crc`, no final XOR."""
    table = CRC8_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc


def crc16_ccitt(data: bytes | bytearray, crc: int = CRC16_START) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021) of `data` continuing from register value `crc`, no final XOR:
    crc' = (crc << 8 mod 2^16) ^ T[(crc >> 8) ^ byte]."""
    table = CRC16_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFF00) ^ table[(crc >> 8) ^ byte]
    return crc


def _check_width(width: int) -> int:
    if width not in CRC_WIDTHS:
        raise ValueError(f"E2E CRC width must be one of {CRC_WIDTHS} bits, got {width!r}")
    return width // 8


def crc_update(width: int, data: bytes | bytearray, crc: int) -> int:
    """The `width`-bit CRC register after `data`, continuing from `crc`."""
    _check_width(width)
    return crc16_ccitt(data, crc) if width == 16 else crc8_j1850(data, crc)


def data_id_crc(data_id: int, width: int = 8) -> int:
    """CRC register after the data ID (low byte, high byte): the start state for every frame of that ID."""
    _check_width(width)
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E data ID must fit 16 bits, got {data_id:#x}")
    return crc_update(width, bytes((data_id & 0xFF, data_id >> 8)), CRC16_START if width == 16 else 0x00)


def challenge_crc(data_id: int, challenge: int, width: int, challenge_width: int) -> int:
    """CRC register after the data ID and then the `challenge_width`-bit challenge (little-endian)."""
    size = _check_width(challenge_width)
    if not 0 <= challenge < 1 << challenge_width:
        raise ValueError(f"E2E challenge must fit {challenge_width} bits, got {challenge!r}")
    return crc_update(width, challenge.to_bytes(size, "little"), data_id_crc(data_id, width))


def crc_of(frame: bytes | bytearray, width: int = 8) -> int:
    """The CRC a frame carries: its first width/8 bytes, little-endian."""
    return int.from_bytes(frame[:_check_width(width)], "little")


def e2e_crc(data_id: int, frame: bytes | bytearray, challenge: int | None = None, width: int = 8,
            challenge_width: int = 8) -> int:
    """The E2E CRC of a frame: over the data ID, the `challenge` if given (it is not sent: the receiver
    knows it), and the bytes after the CRC field (frame[width/8:])."""
    size = _check_width(width)
    start = data_id_crc(data_id, width) if challenge is None else challenge_crc(data_id, challenge, width,
                                                                                 challenge_width)
    return crc_update(width, memoryview(frame)[size:], start)


def protect(data_id: int, frame: bytes | bytearray, challenge: int | None = None, width: int = 8,
            challenge_width: int = 8) -> bytes:
    """The frame with its CRC written into its first width/8 bytes (little-endian)."""
    size = _check_width(width)
    crc = e2e_crc(data_id, frame, challenge, width, challenge_width)
    return crc.to_bytes(size, "little") + bytes(frame[size:])


class CounterTracker:
    """Receive-side check of one stream's rolling counter, a window that never re-synchronises onto a copy.

    With delta = (counter - last) mod 16, `last` the counter of the last frame *accepted*: delta 1 is "ok";
    2 <= delta <= max_delta is "lost:N" with N = delta - 1 frames missed (the frame itself is fresh);
    delta 0 is "repeated" (a copy of the frame accepted last); delta > max_delta is "stale" (an old or
    reordered frame, or a gap too long to tell apart from one). A rejected frame never moves `last`, so a
    copy of a frame already accepted stays a repeat however many stale frames came before it.

    A sender that restarted (or a gap beyond max_delta) is taken back only after `resync_frames`
    rejected frames in a row whose counters run on by exactly 1 each: the last of them re-synchronises
    the window, is itself still rejected ("resync", counted in `resyncs`), and the next in-sequence frame
    is "ok". Copies of one frame never form such a run (their counters repeat). The first frame of a
    stream, or after reset(), is "ok" (or, with `expect` set, must be exactly `expect`).
    """

    __slots__ = ("max_delta", "resync_frames", "last", "ok", "repeated", "stale", "lost", "resyncs",
                 "_candidate", "_run")

    def __init__(self, max_delta: int = 8, resync_frames: int = 3, expect: int | None = None) -> None:
        if not 1 <= max_delta < COUNTER_MODULO:
            raise ValueError(f"max_delta must be in 1..{COUNTER_MODULO - 1}, got {max_delta}")
        if not 2 <= resync_frames <= COUNTER_MODULO:
            raise ValueError(f"resync_frames must be in 2..{COUNTER_MODULO}, got {resync_frames}")
        self.max_delta = max_delta
        self.resync_frames = resync_frames
        self.last: int | None = None if expect is None else (expect - 1) % COUNTER_MODULO
        self.ok = 0
        self.repeated = 0
        self.stale = 0
        self.lost = 0
        self.resyncs = 0
        self._candidate = -1
        self._run = 0

    def check(self, counter: int) -> str:
        """Classify `counter` (0..15): "ok", "lost:N" (accepted), "repeated", "stale" or "resync" (rejected)."""
        last = self.last
        if last is None:
            self.last = counter
            self.ok += 1
            return "ok"
        delta = (counter - last) % COUNTER_MODULO
        if 1 <= delta <= self.max_delta:
            self.last = counter
            self._run = 0
            self.ok += 1
            if delta == 1:
                return "ok"
            self.lost += delta - 1
            return f"lost:{delta - 1}"
        run = self._run + 1 if self._run and counter == (self._candidate + 1) % COUNTER_MODULO else 1
        self._candidate = counter
        if delta == 0:
            self.repeated += 1
            self._run = 0
            return "repeated"
        self.stale += 1
        if run >= self.resync_frames:
            self.last = counter
            self._run = 0
            self.resyncs += 1
            return "resync"
        self._run = run
        return "stale"

    def expected(self) -> int:
        """The counter of the next in-sequence frame (0 before the first)."""
        return 0 if self.last is None else (self.last + 1) % COUNTER_MODULO

    def reset(self) -> None:
        """Forget the last counter (e.g. after the sender restarted); the counts are kept."""
        self.last = None
        self._run = 0
