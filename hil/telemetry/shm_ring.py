"""Single-producer, single-consumer rings of fixed-size records in shared memory (multiprocessing.shared_memory).

Layout: a 64-byte header of little-endian 64-bit slots, then `capacity` (a power of two) records of
`record_size` bytes, the last 8 of each record its sequence number.

    slot 1  consumed   records the consumer is done with (it reads and ships them, then sets consumed)
    slot 2  closing    1 once the producer will write no more
    slot 3… counters   the consumer's progress (COUNTERS): records shipped for good (on disk), and for a
                       CAN-frame ring the frames received and sent among them

Record i is committed when its sequence field reads i + 1: the producer packs the record with its
sequence number last in one `struct.pack_into`, so there is no separate index to store per record
(the hot path is that one call), and the consumer sees a record whole once its sequence number is
there, on hosts that keep stores in order (x86-64).  The producer never waits: with the ring full
(a slow or dead consumer) it counts the record as dropped.  The bench's record layouts (struct
formats) are defined here too, so both sides agree by construction.
"""

from __future__ import annotations

import struct
from multiprocessing import resource_tracker, shared_memory

from hil.telemetry import signals as sig

HEADER_BYTES = 64
_SLOT = struct.Struct("<q")
_CONSUMED, _CLOSING = 8, 16
#: the consumer's counters (header slots 3…5)
COUNTERS = ("shipped", "frames_rx", "frames_tx")
_COUNTER_OFFSET = {name: 24 + 8 * i for i, name in enumerate(COUNTERS)}

#: controller row: t_s, what is present (HAS_LOOP | HAS_BUS), the controller's signals, loop, bus; sequence
CONTROLLER_VALUES = len(sig.CONTROLLER + sig.OBSERVER)
CONTROLLER_ROW = struct.Struct(f"<dd{CONTROLLER_VALUES}d{len(sig.LOOP)}d{len(sig.BUS)}dq")
HAS_LOOP, HAS_BUS = 1, 2
#: plant-truth row: t_s and hil.telemetry.signals.PLANT; sequence
PLANT_ROW = struct.Struct(f"<d{len(sig.PLANT)}dq")
#: CAN frame: timestamp [s], arbitration ID, flags (FRAME_FLAGS), DLC, data (up to CAN FD's 64 bytes); sequence
CAN_FRAME = struct.Struct("<dIBB64s2xq")
FRAME_FLAGS = {"is_rx": 1, "is_extended_id": 2, "is_remote_frame": 4, "is_error_frame": 8, "is_fd": 16,
               "bitrate_switch": 32, "error_state_indicator": 64}


def frame_kwargs(flags: int) -> dict[str, bool]:
    """can.Message's flag arguments from a CAN_FRAME flag byte."""
    return {name: bool(flags & bit) for name, bit in FRAME_FLAGS.items()}


#: an occasional message (a text event, static data, the run's report): payload length, whether the next record
#: continues this payload (a message longer than one record is sent in consecutive parts), the payload; sequence at
#: the end
MESSAGE_BYTES = 4096
MESSAGE_HEAD = struct.Struct("<I?")
SEQUENCE = struct.Struct("<q")


class Ring:
    """One ring; `create` makes it (the producer's process owns and unlinks it), `attach` opens it by name."""

    def __init__(self, shm: shared_memory.SharedMemory, record_size: int, capacity: int, owner: bool) -> None:
        self.shm = shm
        self.buf = shm.buf
        self.record_size = record_size
        self.capacity = capacity
        self.owner = owner

    @classmethod
    def create(cls, record_size: int, capacity: int) -> Ring:
        """A new ring of `capacity` records of `record_size` bytes, zeroed — which also faults every page in now,
        so that the producer's first pass over the ring costs no page faults."""
        if capacity < 1 or capacity & (capacity - 1) or record_size < SEQUENCE.size:
            raise ValueError(f"a ring needs a power-of-two capacity and records of ≥ {SEQUENCE.size} bytes, "
                             f"got {capacity} and {record_size}")
        size = HEADER_BYTES + record_size * capacity
        shm = shared_memory.SharedMemory(create=True, size=size)
        shm.buf[:size] = bytes(size)
        return cls(shm, record_size, capacity, owner=True)

    @classmethod
    def attach(cls, name: str, record_size: int, capacity: int) -> Ring:
        """The ring `name` made by another process (which stays its owner: this one never unlinks it; not for
        the creating process itself, whose resource tracker would then lose track of it)."""
        shm = shared_memory.SharedMemory(name=name)
        # Python < 3.13 registers an attached segment for removal at this process's exit: it is not ours
        resource_tracker.unregister(shm._name, "shared_memory")  # noqa: SLF001 - the documented work-around
        return cls(shm, record_size, capacity, owner=False)

    @property
    def name(self) -> str:
        return self.shm.name

    def offset(self, index: int) -> int:
        """Byte offset of record `index` (any index: it wraps)."""
        return HEADER_BYTES + (index & (self.capacity - 1)) * self.record_size

    def committed(self, index: int) -> bool:
        """Record `index` is there: its sequence field reads index + 1."""
        return SEQUENCE.unpack_from(self.buf, self.offset(index) + self.record_size - SEQUENCE.size)[0] == index + 1

    def written(self, start: int) -> int:
        """The end of the run of committed records from `start` on (the consumer's view of the producer)."""
        end = start
        while end - start < self.capacity and self.committed(end):
            end += 1
        return end

    # ---- indices and flags --------------------------------------------------------------------
    def consumed(self) -> int:
        return _SLOT.unpack_from(self.buf, _CONSUMED)[0]

    def set_consumed(self, consumed: int) -> None:
        _SLOT.pack_into(self.buf, _CONSUMED, consumed)

    def closing(self) -> bool:
        return _SLOT.unpack_from(self.buf, _CLOSING)[0] == 1

    def set_closing(self) -> None:
        _SLOT.pack_into(self.buf, _CLOSING, 1)

    def counter(self, name: str) -> int:
        return _SLOT.unpack_from(self.buf, _COUNTER_OFFSET[name])[0]

    def set_counter(self, name: str, value: int) -> None:
        _SLOT.pack_into(self.buf, _COUNTER_OFFSET[name], value)

    def close(self) -> None:
        """Release this process's mapping; the owner also removes the segment."""
        self.buf = None
        self.shm.close()
        if self.owner:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass
