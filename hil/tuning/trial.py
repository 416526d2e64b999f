"""One tuning trial: a campaign's cells run with the trial's gains, scored by the campaign's [tune] objective.

The trial's gains are overrides `controller.<section>.<gain>` applied after the campaign's [set], with
`run.controller` = the tuned controller, so every cell runs that controller with those gains; the
campaign's groups and axes may not set either (TuningTarget refuses them).  Cells run on a campaign
engine (hil.campaign.engines) into one RowStore for the whole study: a cell id is the hash of its
resolved scenario, gains included, so a cell that already has a row (a trial cut off mid-way and
asked again with the same gains) is not run twice.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Mapping

from hil.campaign.cell import run_cell
from hil.campaign.cells import CampaignPlan, plan_campaign
from hil.campaign.objective import Score, health_bounds, score_rows
from hil.campaign.run import run_cells
from hil.campaign.spec import Campaign
from hil.campaign.store import RowStore
from hil.config.scenario import resolve_scenario
from hil.errors import ConfigError
from hil.tuning.space import Dimension, search_space


def _resolve(plan: CampaignPlan, index: int):
    cell = plan.cells[index]
    return resolve_scenario(plan.base_data, plan.campaign.base_path, dict(cell.overrides), origin="campaign")


def _settings(campaign: Campaign):
    """(where, dotted key) of every override a group or an axis of `campaign` applies."""
    for group in campaign.groups:
        for key in group.overrides:
            yield f'group "{group.name}" set', key
        for axis in group.axes:
            for level in axis.levels:
                for key in level.overrides:
                    yield f'grid "{axis.name}"', key
        for axis in group.random:
            yield f'random "{axis.key}"', axis.key


@dataclass(frozen=True)
class TuningTarget:
    """The campaign with `run.controller` = `controller`, the controller's search space, its own gains and
    each cell's drive-health bounds (which the gains do not change)."""

    campaign: Campaign
    controller: str
    section: str
    space: tuple[Dimension, ...]
    own_gains: Mapping[str, Any]
    bounds: tuple[Mapping[str, float], ...]
    cell_ids: tuple[str, ...]

    @classmethod
    def of(cls, campaign: Campaign, controller: str) -> TuningTarget:
        from hil.config.controllers import entry

        if campaign.tune is None:
            raise ConfigError(f"{campaign.path}: tune", "the campaign has no [tune] table, so no objective",
                              "add one: [tune] objective = { rmse_speed_vs_ref_true = 1.0 } (docs/tuning.md)")
        found = entry(controller, "--controller")
        space = search_space(controller, found.gains_cls)
        tuned = {f"controller.{found.section}.{d.name}" for d in space}
        for where, key in _settings(campaign):
            if key == "run.controller" or key in tuned:
                raise ConfigError(f"{campaign.path}: {where}: {key}",
                                  "a tuning campaign may not set the controller or a tuned gain per cell",
                                  "tune gives run.controller = --controller and the trial's gains to every cell; "
                                  "move the setting to [set] or drop it")
        base = campaign.with_set({"run.controller": controller})
        plan = plan_campaign(base)
        scenarios = [_resolve(plan, i) for i in range(len(plan.cells))]
        gains = scenarios[0].gains[controller]
        return cls(base, controller, found.section, space, MappingProxyType(dataclasses.asdict(gains)),
                   tuple(health_bounds(s, campaign.tune) for s in scenarios), tuple(c.cell_id for c in plan.cells))

    def overrides(self, params: Mapping[str, Any]) -> dict[str, Any]:
        return {f"controller.{self.section}.{name}": value for name, value in params.items()}

    def plan(self, params: Mapping[str, Any]) -> CampaignPlan:
        """The cells with `params` applied; ConfigError when the gains are invalid (the trial then loses)."""
        plan = plan_campaign(self.campaign.with_set(self.overrides(params)))
        if len(plan.cells) != len(self.bounds):
            raise RuntimeError(f"the gains changed the campaign's cell count ({len(plan.cells)} != {len(self.bounds)})")
        return plan

    def warm_up(self) -> None:
        """Run the first cell in this process: its compiled kernels are then loaded here, and every worker
        forked from here inherits them instead of loading them from the cache for every trial."""
        plan = plan_campaign(self.campaign)
        run_cell(plan.task(plan.cells[0]))


class TrialRows(RowStore):
    """The study's rows.jsonl: every cell of every trial, each row tagged with its trial and gains."""

    tags: Mapping[str, Any] = MappingProxyType({})

    def append(self, row: dict) -> None:
        super().append({**row, **self.tags})


@dataclass(frozen=True)
class TrialResult:
    score: Score | None
    value: float
    gains: Mapping[str, Any]
    invalid: str | None
    interrupted: bool
    ran: int
    cpu_s: float


def run_trial(target: TuningTarget, params: Mapping[str, Any], index: int, engine, store: TrialRows) -> TrialResult:
    """Evaluate `params` on every cell of the target campaign (see the module docstring)."""
    spec = target.campaign.tune
    try:
        plan = target.plan(params)
    except ConfigError as exc:  # the key is "<campaign>: [set]: controller.<section>.<gain> = value"
        gains = {**target.own_gains, **params}
        invalid = f"{exc.key.rsplit(': ', 1)[-1]}: {exc.problem}"
        return TrialResult(None, 2.0 * spec.penalty, MappingProxyType(gains), invalid, False, 0, 0.0)
    gains = dataclasses.asdict(_resolve(plan, 0).gains[target.controller])
    store.tags = MappingProxyType({"trial": index, **{f"gain.{k}": v for k, v in params.items()}})
    ran, _, interrupted = run_cells(plan, engine, store, progress=False)
    rows = store.table_rows(plan)
    cpu_s = math.fsum(r.get("cpu_s") or 0.0 for r in rows if r.get("trial") == index)
    if interrupted or len(rows) != len(plan.cells):
        return TrialResult(None, math.nan, MappingProxyType(gains), None, True, ran, cpu_s)
    score = score_rows(rows, target.bounds, spec)
    return TrialResult(score, score.value, MappingProxyType(gains), None, False, ran, cpu_s)
