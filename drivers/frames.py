"""What can be wrong with a received or to-be-sent frame, and per-kind counts of it."""

from __future__ import annotations

#: Kinds of bad frames, as FrameError.kind and as FrameCounters fields:
#: dlc: wrong length for the ID; crc: E2E CRC mismatch; counter: repeated or stale rolling counter;
#: range: value outside the signal's range or enumeration; nan: non-finite value (encode side);
#: unknown_id: an ID this node does not consume; decode: cantools could not decode (e.g. bad page);
#: seq: a valid frame for the wrong control period (counted by the node, never raised here).
ERROR_KINDS = ("dlc", "crc", "counter", "range", "nan", "unknown_id", "decode", "seq")

#: Saturation value of the 16-bit rx_* counters in the status frames.
STATUS_COUNT_MAX = 0xFFFF


class FrameError(Exception):
    """A frame that must not be used (decode side) or cannot be sent (encode side).

    `kind` is one of ERROR_KINDS; `frame_id` and `signal` name the culprit where known.
    """

    def __init__(self, kind: str, message: str, frame_id: int | None = None, signal: str | None = None) -> None:
        if kind not in ERROR_KINDS:
            raise ValueError(f"unknown frame error kind {kind!r}; expected one of {ERROR_KINDS}")
        self.kind = kind
        self.frame_id = frame_id
        self.signal = signal
        super().__init__(message)


class FrameCounters:
    """Per-kind counts of everything a node received: `ok` plus one field per ERROR_KINDS entry, and `lost`.

    `lost` counts frames missed according to counter gaps (the frame that revealed the gap is `ok`).
    Every received data frame increments exactly one of `ok` and the ERROR_KINDS fields; error kinds
    are counted through `count`, which keeps `rejected` (their sum) current for the per-tick readers.
    """

    #: the counts of a report: frames accepted, frames missed, one field per error kind
    COUNTS = ("ok", "lost", *ERROR_KINDS)
    __slots__ = (*COUNTS, "rejected")

    def __init__(self) -> None:
        self.ok = 0
        self.lost = 0
        self.rejected = 0
        for kind in ERROR_KINDS:
            setattr(self, kind, 0)

    def count(self, kind: str) -> None:
        """Add one rejected frame of `kind` (one of ERROR_KINDS)."""
        setattr(self, kind, getattr(self, kind) + 1)
        self.rejected += 1

    @property
    def received(self) -> int:
        """All frames classified so far: ok + every error kind."""
        return self.ok + self.rejected

    def as_dict(self) -> dict[str, int]:
        """{"ok": n, "lost": n, kind: n, ...} for reports and JSON."""
        return {name: getattr(self, name) for name in self.COUNTS}

    def status_signals(self) -> dict[str, int]:
        """The rx_* signals of PLANT_STATUS / CTRL_STATUS pages 1..3, saturated at 65535."""
        return {f"rx_{name}": min(getattr(self, name), STATUS_COUNT_MAX) for name in (*ERROR_KINDS, "lost")}
