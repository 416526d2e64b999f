"""Read a saved .rrd recording back into numpy (offline side: tests, figures, reports).

Uses the Rerun 0.41 chunk API: `rerun.chunk.RrdReader(path).stream()` yields one Arrow record
batch per chunk; time series chunks carry a `bench_time` duration column and a
`Scalars:scalars` list column.  Chunks of one entity are concatenated and sorted by time.
"""

from __future__ import annotations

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
    """The chunks of `path`; a file the reader refuses as a whole (it scans the file first) is read again
    cut before the message its error names (`start N`), until a prefix reads: what the damage left. The
    cut is noted in `rec.cut`."""
    try:
        chunks = list(RrdReader(path).stream())
    except Exception as exc:  # noqa: BLE001 - rerun raises RuntimeError for truncated/corrupt files
        rec.cut = f"{path}: damaged ({exc})"
        chunks = _chunks_before_damage(path, str(exc))
        rec.cut += f"; {len(chunks)} chunks before the damage recovered"
    return chunks


def _chunks_before_damage(path: Path, error: str) -> list:
    """Chunks of the longest prefix of `path` that ends before each message the reader names as bad."""
    import re
    import tempfile
    import warnings

    data = path.read_bytes()
    with tempfile.TemporaryDirectory() as folder:
        prefix_path = Path(folder) / path.name
        for _ in range(MAX_RECOVERY_TRIES):
            match = re.search(r"start (\d+)", error)
            end = int(match.group(1)) - MESSAGE_HEADER_BYTES if match else 0
            if not 0 < end < len(data):
                return []
            data = data[:end]  # before the damaged message's header: a prefix that ends on a message boundary
            prefix_path.write_bytes(data)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # "no footer/manifest": expected of a cut file
                    return list(RrdReader(prefix_path).stream())
            except Exception as exc:  # noqa: BLE001
                error = str(exc)
    return []


#: how many times a damaged recording is cut shorter before export gives up on it
MAX_RECOVERY_TRIES = 8
#: an RRD message's header ahead of the payload whose `start` the reader's error names (kind, length: u64 each)
MESSAGE_HEADER_BYTES = 16


def read_rrd(path: str | Path) -> Recording:
    """Every scalar series, static scalar, text event and static document of the first recording in `path`.

    A truncated or corrupt file gives what its chunks before the damage hold, and `cut` names the damage
    (the reader's error) and how many chunks were recovered, instead of raising."""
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
