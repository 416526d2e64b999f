"""Rerun recordings of chosen campaign cells: each re-run alone with a `save` sink (a worker keeps no traces)."""

from __future__ import annotations

from pathlib import Path

from hil.campaign.cells import CampaignPlan, Cell
from hil.config.scenario import resolve_scenario

RECORDINGS_DIR = "worst"


def record_cell(plan: CampaignPlan, cell: Cell, out_dir: Path) -> Path:
    """Re-run `cell` as the campaign ran it, recording every tick; the .rrd file's path.

    Offline: `<out_dir>/cell-<index>.rrd`; lockstep: the bench's `<out_dir>/cell-<index>/recording.rrd`.
    """
    from hil.telemetry.sink import SinkSpec

    scenario = resolve_scenario(plan.base_data, plan.campaign.base_path, cell.overrides, origin="campaign cell")
    out_dir.mkdir(parents=True, exist_ok=True)
    if plan.lockstep:
        from hil.session.bench import run_bench

        run = run_bench(scenario, f"virtual:record-{cell.cell_id}", True, out_dir / f"cell-{cell.index}",
                        rerun=SinkSpec("save"), progress=False)
        return Path(run.report["recording"])
    from hil.engine.sil import run_sil
    from hil.telemetry.run import RunTelemetry

    path = out_dir / f"cell-{cell.index}.rrd"
    with RunTelemetry(SinkSpec("save", path=path), out_dir) as telemetry:
        telemetry.log_machine(scenario.plant.nominal, scenario.plant.true_pars)
        run_sil(scenario, recorder=telemetry.recorder())
    return path
