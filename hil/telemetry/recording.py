"""Read a saved .rrd recording back into numpy (offline side: tests, figures, reports).

Uses the Rerun 0.41 chunk API: `rerun.chunk.RrdReader(path).stream()` yields one Arrow record
batch per chunk; time series chunks carry a `bench_time` duration column and a
`Scalars:scalars` list column.  Chunks of one entity are concatenated and sorted by time.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rerun.chunk import RrdReader

from hil.telemetry import signals as sig
from hil.errors import BenchError

_SCALARS = "Scalars:scalars"
_TEXT = "TextLog:text"
_DOCUMENT = "TextDocument:text"
_LEVEL = "TextLog:level"


@dataclass
class Recording:
    """Time series `series[path] = (t_s, values)`, static scalars, text events and documents, by absolute entity
    path."""

    series: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    static: dict[str, float] = field(default_factory=dict)
    events: dict[str, list[tuple[float, str, str]]] = field(default_factory=dict)
    #: static text documents (the machine-data table, the run's report) by entity path
    documents: dict[str, str] = field(default_factory=dict)
    #: where a damaged file stopped being readable (None: read to its end)
    cut: str | None = None

    def prefixes(self) -> list[str]:
        """The recorder prefixes present ('' for the root), in path order."""
        found = set()
        for path in self.series:
            for s in sig.TIME_SERIES:
                if path == f"/{s.path}":
                    found.add("")
                elif path.endswith(f"/{s.path}"):
                    found.add(path[1 : -len(s.path) - 1])
        return sorted(found)

    def run(self, prefix: str = "") -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The time series of one prefix keyed by signal name (hil.telemetry.signals), as hil.telemetry.figures takes them."""
        out = {}
        for s in sig.TIME_SERIES:
            path = sig.entity_path(prefix, s.path)
            if path in self.series:
                out[s.name] = self.series[path]
        return out


def _first_values(column) -> list:
    """One value per row of a list<…> column (None for an empty row)."""
    return [row[0] if row else None for row in column.to_pylist()]


def _readable_chunks(path: Path, rec: Recording):
    """The chunks of `path`; a file the reader refuses as a whole (truncated, or bytes flipped) gives the
    chunks of the longest run of whole messages from its start that still reads (_longest_readable_prefix),
    and `rec.cut` names the damage: the byte offset where the readable part ends, the file's size, the
    reader's error and how many chunks came before."""
    try:
        return list(RrdReader(path).stream())
    except Exception as exc:  # noqa: BLE001 - rerun raises RuntimeError for truncated/corrupt files
        error = str(exc)
    data = path.read_bytes()
    chunks, offset = _longest_readable_prefix(path.name, data)
    rec.cut = (f"{path}: damaged at byte {offset} of {len(data)} ({error}); "
               f"{len(chunks)} chunks before the damage recovered")
    return chunks


def _message_ends(data: bytes) -> list[int]:
    """End offsets of the framed messages after the file header, up to the end-of-stream message or the
    first header that cannot be one (an unknown kind, or a length beyond the file): RRD messages are
    (kind u64, length u64, payload) little-endian after a FILE_HEADER_BYTES header."""
    ends = []
    pos = FILE_HEADER_BYTES
    while pos + MESSAGE_HEADER_BYTES <= len(data):
        kind, length = struct.unpack_from("<QQ", data, pos)
        end = pos + MESSAGE_HEADER_BYTES + length
        if kind not in MESSAGE_KINDS or end > len(data):
            break
        ends.append(end)
        pos = end
    return ends


def _longest_readable_prefix(name: str, data: bytes) -> tuple[list, int]:
    """(chunks, end offset) of the longest prefix of whole messages that the reader takes, found by
    bisection over the message ends (a prefix of a readable prefix reads too, counting one that holds no
    recording-store chunk yet as read with none); ([], 0) if none does."""
    import tempfile
    import warnings

    if data[:len(RRD_MAGIC)] != RRD_MAGIC:
        return [], 0
    ends = _message_ends(data)
    with tempfile.TemporaryDirectory() as folder:

        def chunks_of(count: int) -> list | None:
            # a file of its own per prefix: the chunks already read may still map the bytes of an earlier one
            prefix_path = Path(folder) / f"{count}-{name}"
            prefix_path.write_bytes(data[:ends[count - 1]])
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # "no footer/manifest": expected of a cut file
                    return list(RrdReader(prefix_path).stream())
            except Exception as exc:  # noqa: BLE001
                # a prefix that ends before the recording store's first chunk (the blueprint's messages come
                # first) holds nothing yet but is not damaged: without this the bisection took it for the damage
                return [] if NO_STORE_YET in str(exc) else None

        best, best_count = [], 0
        lo, hi = 1, len(ends)
        while lo <= hi:
            middle = (lo + hi) // 2
            got = chunks_of(middle)
            if got is None:
                hi = middle - 1
            else:
                best, best_count, lo = got, middle, middle + 1
    return best, ends[best_count - 1] if best_count else FILE_HEADER_BYTES


#: the .rrd file header: magic, version (4 bytes), options (4 bytes)
RRD_MAGIC = b"RRF2"
FILE_HEADER_BYTES = 12
#: an RRD message's header ahead of its payload (kind, length: u64 each)
MESSAGE_HEADER_BYTES = 16
#: what RrdReader says of a file with no chunk of the recording store (yet)
NO_STORE_YET = "No recording store found"
#: message kinds of a recording (0 ends the stream, then the footer follows)
MESSAGE_KINDS = (1, 2, 3)


def read_rrd(path: str | Path) -> Recording:
    """Every scalar series, static scalar, text event and static document of the first recording in `path`.

    A truncated or corrupt file gives what its chunks before the damage hold, and `cut` names the damage
    (the byte offset where the readable part ends, the reader's error, how many chunks were recovered)
    instead of raising."""
    path = Path(path)
    if not path.is_file():
        raise BenchError(f"{path}: no such recording file")
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    rec = Recording()
    for chunk in _readable_chunks(path, rec):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        entity = chunk.entity_path
        if _SCALARS in names:
            values = np.array([np.nan if v is None else v for v in _first_values(batch.column(_SCALARS))], dtype=float)
            if chunk.is_static:
                rec.static[entity] = float(values[-1])
            elif sig.TIMELINE in names:
                t_ns = batch.column(sig.TIMELINE).cast("int64").to_numpy(zero_copy_only=False)
                parts.setdefault(entity, []).append((t_ns / 1e9, values))
        elif _DOCUMENT in names and chunk.is_static:
            texts = [t for t in _first_values(batch.column(_DOCUMENT)) if t is not None]
            if texts:
                rec.documents[entity] = texts[-1]
        elif _TEXT in names and sig.TIMELINE in names:
            t_ns = batch.column(sig.TIMELINE).cast("int64").to_numpy(zero_copy_only=False)
            texts = _first_values(batch.column(_TEXT))
            levels = _first_values(batch.column(_LEVEL)) if _LEVEL in names else ["INFO"] * len(texts)
            rec.events.setdefault(entity, []).extend(zip((t_ns / 1e9).tolist(), texts, levels))
    for entity, pieces in parts.items():
        t_s = np.concatenate([p[0] for p in pieces])
        values = np.concatenate([p[1] for p in pieces])
        order = np.argsort(t_s, kind="stable")
        rec.series[entity] = (t_s[order], values[order])
    for events in rec.events.values():
        events.sort(key=lambda e: e[0])
    return rec


def merge_recordings(recordings: list[Recording]) -> Recording:
    """The recordings of one run (recording.rrd, plant.rrd: disjoint entities) as one; `cut` joins their damage notes."""
    merged = Recording()
    for rec in recordings:
        merged.series.update(rec.series)
        merged.static.update(rec.static)
        for entity, events in rec.events.items():
            merged.events.setdefault(entity, []).extend(events)
    for events in merged.events.values():
        events.sort(key=lambda e: e[0])
    merged.cut = "; ".join(rec.cut for rec in recordings if rec.cut) or None
    return merged
