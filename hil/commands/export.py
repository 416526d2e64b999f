"""`pmsm-bench export RUN_DIR|RECORDING.rrd --format parquet|csv`: a run's recording as one table.

Every signal (controller, observers, loop timing, bus counters, plant truth) is a column on the
bench_time axis (`bench_time_s`), one row per recorded tick (hil.telemetry.export); the run's
report.json, units, static machine data and events travel with it (Parquet key-value metadata, or
a `<file>.json` sidecar for CSV). Open it with pandas (`pd.read_parquet`), polars, MATLAB
(`parquetread`, `readtable`) or a spreadsheet (CSV).

A damaged recording (truncated, or bytes flipped) gives the rows before the damage and one line naming
where it is (byte offset, and the last bench time exported; hil.telemetry.recording).

Exit status: 0 written; 1 written from a damaged recording (the rows up to the cut); 2 bad input,
nothing written (no recording, unknown format, unwritable output, an unreadable report.json, no time
series left before the damage).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hil.commands import options, status


def add_export_arguments(p: argparse.ArgumentParser) -> None:
    from hil.telemetry.export import FORMATS

    p.add_argument("source", metavar="RUN_DIR|RECORDING.rrd",
                   help="a run folder (recording.rrd, plant.rrd and report.json in it) or one .rrd file")
    p.add_argument("--format", choices=FORMATS, default="parquet", help="table format (default parquet)")
    p.add_argument("-o", "--output", metavar="FILE",
                   help="output file (default: recording.<format> in the run folder, or the .rrd's name with the format's suffix)")
    options.add_json(p, "what was written")


def default_output(source: Path, fmt: str) -> Path:
    """recording.<fmt> in a run folder; <name>.<fmt> beside a .rrd file."""
    return source / f"recording.{fmt}" if source.is_dir() else source.with_suffix(f".{fmt}")


def run_export(args: argparse.Namespace) -> int:
    from hil.errors import ConfigError
    from hil.telemetry.export import recording_table, run_recordings, write_table

    source = Path(args.source)
    paths, report_path = run_recordings(source)
    out = Path(args.output) if args.output else default_output(source, args.format)
    if not out.parent.is_dir():
        raise ConfigError("--output", f"{out}: directory {out.parent} does not exist")
    try:
        report = json.loads(report_path.read_text()) if report_path else None
    except (OSError, ValueError) as exc:
        raise ConfigError(str(report_path), f"is not a readable report ({exc})",
                          "restore it from the run, or export the .rrd file alone") from None
    table = recording_table(paths)
    try:
        written = write_table(table, out, args.format, report)
    except OSError as exc:
        raise ConfigError("--output", f"cannot write {out}: {exc.strerror or exc}") from None
    summary = {"written": [str(p) for p in written], "rows": int(table.t_s.size), "columns": 1 + len(table.columns),
               "sources": list(table.sources), "report": str(report_path) if report_path else None,
               "cut": list(table.cuts)}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"pmsm-bench export: {summary['rows']} rows × {summary['columns']} columns from "
              f"{', '.join(summary['sources'])} → {', '.join(summary['written'])}"
              + ("" if report_path else " (no report.json found: no run metadata)"), file=sys.stderr)
    for cut in table.cuts:
        print(f"pmsm-bench export: damaged recording: {cut}; exported what came before "
              f"(up to bench time {float(table.t_s[-1]) if table.t_s.size else 0.0:.3f} s)", file=sys.stderr)
    return status.FAILED if table.cuts else status.PASSED
