"""Where a run's files go: its output folder and its report.json."""

from __future__ import annotations

import time
from pathlib import Path

from hil.results.report import to_json


def out_dir_for(out: str | None, scenario, label: str) -> Path:
    """`out`, else runs/<scenario stem>-<label>-<local time>."""
    if out:
        return Path(out)
    return Path("runs") / f"{Path(scenario.path).stem}-{label}-{time.strftime('%Y%m%d-%H%M%S')}"


def write_report(out_dir: Path, report: dict) -> Path:
    """Write `report` as out_dir/report.json (one JSON object and a newline); returns the path."""
    path = out_dir / "report.json"
    path.write_text(to_json(report) + "\n")
    return path
