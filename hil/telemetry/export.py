"""A run's recording as one table: every time series a column on the bench_time axis, plus the run's metadata.

`recording_table(paths)` reads the .rrd files of one run (`recording.rrd`, and `plant.rrd` where the
plant was a process of its own: same recording id) with hil.telemetry.recording.read_rrd and aligns
every signal of hil.telemetry.signals — controller, observers, loop timing, bus counters, plant
truth — on the union of their bench_time stamps (whole nanoseconds, as recorded): one row per
stamp, NaN where a signal has no sample.  Column names are the signal names (`omega_m`,
`omega_m_true`, `frames_tx`, …); a recording of several controllers (`simulate --compare`) prefixes
them, `backstepping/omega_m`.  The derived −w_1 is left out (it is −`w_1`).

`write_table` writes Parquet (the metadata in the file: key-value metadata `pmsm_bench.report`,
`pmsm_bench.columns`, `pmsm_bench.static`, `pmsm_bench.events`, `pmsm_bench.sources`, JSON each; and
each field's `unit` and `meaning`) or CSV (a header row and one row per stamp, an empty cell where there is no value; the
same metadata in a sidecar `<file>.json`).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from hil.errors import BenchError
from hil.telemetry import signals as sig
from hil.telemetry.recording import merge_recordings, read_rrd

FORMATS = ("parquet", "csv")
TIME_COLUMN = "bench_time_s"
_EXPORTED = sig.CONTROLLER + sig.OBSERVER + sig.LOOP + sig.BUS + sig.PLANT


@dataclass(frozen=True)
class Column:
    """One exported column: its name in the table, the signal it holds, and where it was recorded."""

    name: str
    signal: sig.Signal
    entity_path: str


@dataclass(frozen=True)
class RecordingTable:
    """Columns aligned on `t_s` (bench time [s]); `values[name]` per column; text events and static data."""

    t_s: np.ndarray
    columns: tuple[Column, ...]
    values: dict[str, np.ndarray]
    events: dict[str, list[tuple[float, str, str]]]
    static: dict[str, float]
    sources: tuple[str, ...]
    #: where damaged recordings stopped being readable (hil.telemetry.recording.read_rrd); empty: read whole
    cuts: tuple[str, ...] = ()

    def metadata(self, report: dict | None) -> dict:
        """What travels with the table: the run's report, each column's unit/meaning/entity, static data, events."""
        return {
            "report": report,
            "columns": {TIME_COLUMN: {"unit": "s", "meaning": "bench time since the start of the run",
                                      "entity_path": sig.TIMELINE},
                        **{c.name: {"unit": c.signal.unit, "meaning": c.signal.meaning, "entity_path": c.entity_path}
                           for c in self.columns}},
            "static": self.static,
            "events": {path: [{"t_s": t, "text": text, "level": level} for t, text, level in events]
                       for path, events in self.events.items()},
            "sources": list(self.sources),
        }


def run_recordings(source: str | Path) -> tuple[list[Path], Path | None]:
    """(the .rrd files of a run, its report.json or None) for a run folder or one .rrd file.

    A folder gives its recording.rrd and plant.rrd (whichever exist); a file gives itself, and the
    report.json beside it when there is one. BenchError naming the source when there is no recording.
    """
    source = Path(source)
    if source.is_dir():
        paths = [p for p in (source / "recording.rrd", source / "plant.rrd") if p.is_file()]
        if not paths:
            raise BenchError(f"{source}: no recording.rrd in this folder (was the run made with --rerun off?)")
        report = source / "report.json"
    elif source.is_file():
        if source.suffix != ".rrd":
            raise BenchError(f"{source}: not a Rerun recording (.rrd); give a run folder or its recording.rrd")
        paths = [source]
        report = source.with_name("report.json")
    else:
        raise BenchError(f"{source}: no such run folder or recording")
    return paths, report if report.is_file() else None


def recording_table(paths: Sequence[str | Path]) -> RecordingTable:
    """Every signal of the recordings `paths` (one run) as columns on the union of their bench_time stamps."""
    recordings = [read_rrd(path) for path in paths]
    cuts = [rec.cut for rec in recordings if rec.cut]
    merged = merge_recordings(recordings)
    prefixes = merged.prefixes()
    if not prefixes:
        cut = f" ({'; '.join(cuts)})" if cuts else ""
        raise BenchError(f"{', '.join(map(str, paths))}: no bench time series in the recording{cut}")
    found: list[tuple[Column, np.ndarray, np.ndarray]] = []
    for prefix in prefixes:
        for s in _EXPORTED:
            path = sig.entity_path(prefix, s.path)
            if path in merged.series:
                t_s, values = merged.series[path]
                name = f"{prefix}/{s.name}" if prefix else s.name
                found.append((Column(name, s, path), np.round(t_s * 1e9).astype(np.int64), values))
    stamps_ns = np.unique(np.concatenate([t for _, t, _ in found]))
    values_of: dict[str, np.ndarray] = {}
    for column, t_ns, values in found:
        filled = np.full(stamps_ns.size, np.nan)
        filled[np.searchsorted(stamps_ns, t_ns)] = values
        values_of[column.name] = filled
    return RecordingTable(stamps_ns / 1e9, tuple(c for c, _, _ in found), values_of, merged.events,
                          merged.static, tuple(str(p) for p in paths), tuple(cuts))


def write_table(table: RecordingTable, out: str | Path, fmt: str, report: dict | None = None) -> list[Path]:
    """Write `table` as `fmt` ("parquet" | "csv") to `out`; CSV also writes `<out>.json`. Returns the files written."""
    out = Path(out)
    if fmt not in FORMATS:
        raise BenchError(f"unknown export format {fmt!r}; use one of {', '.join(FORMATS)}")
    metadata = table.metadata(report)
    fields = [pa.field(TIME_COLUMN, pa.float64(), metadata={"unit": "s"})]
    fields += [pa.field(c.name, pa.float64(), metadata={"unit": c.signal.unit, "meaning": c.signal.meaning})
               for c in table.columns]
    # CSV: NaN (no sample) as an empty cell, which pandas, polars, MATLAB and spreadsheets all read as missing
    as_null = fmt == "csv"
    arrays = [pa.array(table.t_s)] + [pa.array(table.values[c.name], from_pandas=as_null) for c in table.columns]
    if fmt == "parquet":
        import pyarrow.parquet as pq

        schema = pa.schema(fields, metadata={f"pmsm_bench.{k}": json.dumps(v) for k, v in metadata.items()})
        pq.write_table(pa.Table.from_arrays(arrays, schema=schema), out)
        return [out]
    import pyarrow.csv as pcsv

    pcsv.write_csv(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), out)
    sidecar = out.with_name(out.name + ".json")
    sidecar.write_text(json.dumps(metadata, indent=1) + "\n")
    return [out, sidecar]
