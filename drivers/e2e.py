"""End-to-end protection in the style of AUTOSAR E2E profile 1: CRC-8 SAE J1850 and rolling counters.

CRC: polynomial x^8 + x^4 + x^3 + x^2 + 1 (0x1D), MSB first, not reflected, start value 0x00 and
final XOR 0x00 as profile 1 specifies (plain SAE J1850 uses 0xFF/0xFF; profile 1 cancels both), computed
over the 16-bit data ID (low byte, then high byte: profile 1's DATAID_BOTH) followed by the frame bytes
1..DLC-1. The CRC itself sits in byte 0, the 4-bit counter in the low nibble of byte 1.

Counter: each sender increments its own counter modulo 16 per frame of a message (profile 1 stops at
14; the full nibble is used here). The receiver classifies the difference to the last counter it saw.
"""

from __future__ import annotations

POLY_J1850 = 0x1D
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


CRC8_TABLE = _crc8_table(POLY_J1850)


def crc8_j1850(data: bytes | bytearray, crc: int = 0x00) -> int:
    """CRC-8 (poly 0x1D) of `data` continuing from register value `crc`, no final XOR."""
    table = CRC8_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc


def data_id_crc(data_id: int) -> int:
    """CRC register after the data ID (low byte, high byte): the start state for every frame of that ID."""
    if not 0 <= data_id <= 0xFFFF:
        raise ValueError(f"E2E data ID must fit 16 bits, got {data_id:#x}")
    return crc8_j1850(bytes((data_id & 0xFF, data_id >> 8)))


def e2e_crc(data_id: int, frame: bytes | bytearray) -> int:
    """Profile-1 CRC of a frame: over the data ID and frame[1:] (frame[0] is where the CRC goes)."""
    return crc8_j1850(memoryview(frame)[1:], data_id_crc(data_id))


def protect(data_id: int, frame: bytes | bytearray) -> bytes:
    """The frame with its CRC written into byte 0."""
    return bytes((e2e_crc(data_id, frame),)) + bytes(frame[1:])


class CounterTracker:
    """Receive-side check of one stream's rolling counter.

    With delta = (counter - last) mod 16: delta 1 is "ok"; delta 0 is "repeated" (the same frame again);
    2 <= delta <= max_delta is "lost:N" with N = delta - 1 frames missed (the frame itself is fresh);
    delta > max_delta is "stale" (an old or reordered frame, or a gap too long to tell apart from one).
    Every check re-synchronises on the received counter, so one bad frame costs one rejection.
    The first frame of a stream is "ok".
    """

    __slots__ = ("max_delta", "last", "ok", "repeated", "stale", "lost")

    def __init__(self, max_delta: int = 8) -> None:
        if not 1 <= max_delta < COUNTER_MODULO:
            raise ValueError(f"max_delta must be in 1..{COUNTER_MODULO - 1}, got {max_delta}")
        self.max_delta = max_delta
        self.last: int | None = None
        self.ok = 0
        self.repeated = 0
        self.stale = 0
        self.lost = 0

    def check(self, counter: int) -> str:
        """Classify `counter` (0..15) against the previous one: "ok", "repeated", "lost:N" or "stale"."""
        last = self.last
        self.last = counter
        if last is None:
            self.ok += 1
            return "ok"
        delta = (counter - last) % COUNTER_MODULO
        if delta == 1:
            self.ok += 1
            return "ok"
        if delta == 0:
            self.repeated += 1
            return "repeated"
        if delta <= self.max_delta:
            self.ok += 1
            self.lost += delta - 1
            return f"lost:{delta - 1}"
        self.stale += 1
        return "stale"

    def reset(self) -> None:
        """Forget the last counter (e.g. after the sender restarted); the counts are kept."""
        self.last = None
