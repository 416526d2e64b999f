"""Run a campaign from Python: what `pmsm-bench campaign CAMPAIGN --out DIR` does, on the local process pool."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from hil.api.tables import to_pandas
from hil.errors import ConfigError


@dataclass(frozen=True)
class CampaignResult:
    """A finished (or interrupted) campaign: `folder` (rows.jsonl, results.parquet/.csv, report.md, summary.json,
    heat-maps), `table` its results as a pyarrow.Table (one row per cell: cell, cell_id, group, the axes,
    status, error, the metrics, wall_s, cpu_s), `summary` summary.json as a dict, `report` report.md's text."""

    folder: Path
    table: pa.Table
    summary: dict
    report: str

    def to_pandas(self):
        """`table` as a pandas.DataFrame (needs the extra: pip install 'pmsm-bench[pandas]')."""
        return to_pandas(self.table)


def run_campaign(campaign: str | Path, *, out: str | Path, workers: int | None = None, lockstep: bool = False,
                 resume: bool = False, record_worst: int = 0, progress: bool = False) -> CampaignResult:
    """Run the campaign file `campaign` (or a built-in campaign's name, "quick") into the folder `out` on a
    local pool of `workers` processes (default: all cores), offline or with `lockstep` over the embedded
    virtual bus; `resume` continues a campaign in `out` (skips the cells with a row); `record_worst` N re-runs
    the N worst cells with a recording each.  Returns a CampaignResult (an interrupted campaign's too: then
    `summary["interrupted"]` is True and the rows so far are kept).  ConfigError naming the key or argument
    for bad input, before anything runs."""
    from hil.campaign.cell import METRICS
    from hil.campaign.cells import plan_campaign
    from hil.campaign.engines import ProcessPool, default_workers
    from hil.campaign.run import execute_campaign
    from hil.campaign.spec import load_campaign
    from hil.campaign.store import check_out_dir

    workers = default_workers() if workers is None else workers
    if workers < 1:
        raise ConfigError("workers", f"needs at least 1 worker, got {workers}")
    if record_worst < 0:
        raise ConfigError("record_worst", f"must be ≥ 0, got {record_worst}")
    plan = plan_campaign(load_campaign(campaign, METRICS), lockstep=lockstep)
    folder = Path(out)
    check_out_dir(folder, resume)
    engine = ProcessPool(workers)
    try:
        run = execute_campaign(plan, engine, folder, resume=resume, progress=progress, record_worst=record_worst)
    finally:
        engine.close()
    return CampaignResult(folder, pq.read_table(run.files["parquet"]),
                          json.loads(run.files["summary"].read_text(encoding="utf-8")), run.report)
