"""A campaign's cells: every group expanded, every cell's scenario validated and identified, before any runs.

A cell's overrides, in the order applied: the campaign's [set], its group's set, then each grid
axis's level and each random axis's draw.  Its id is the first 16 hex digits of the SHA-256 of
the fully resolved scenario (every value, defaults included, as the scenario reader produced it)
and the engine ("offline" or "lockstep"): cells that resolve to the same run (the nominal cell of
several one-factor-at-a-time groups) share an id and run once, as one cell that belongs to each of
those groups; `--resume` recognises a finished cell by its id.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from hil.campaign.cell import CellTask
from hil.campaign.spec import Campaign, Group
from hil.config.overrides import OverrideError, format_value
from hil.config.scenario import Scenario, read_scenario_data, resolve_scenario
from hil.errors import ConfigError


@dataclass(frozen=True)
class Cell:
    """One run of the campaign: `params` are its axis values (label of a named axis), by axis name.

    `groups`: every group that has this run (the first one's overrides are the ones applied).
    """

    index: int
    cell_id: str
    groups: tuple[str, ...]
    params: Mapping[str, Any]
    overrides: Mapping[str, Any]


@dataclass(frozen=True)
class CampaignPlan:
    campaign: Campaign
    base_data: dict[str, Any]
    lockstep: bool
    cells: tuple[Cell, ...]
    duplicates: int

    def task(self, cell: Cell) -> CellTask:
        return CellTask(cell.index, cell.cell_id, self.campaign.base_path, self.base_data,
                        tuple(cell.overrides.items()), self.lockstep)


def cell_id_of(scenario: Scenario, lockstep: bool) -> str:
    """16 hex digits of SHA-256 over the engine and the resolved scenario (its path and overrides left out)."""
    resolved = dataclasses.replace(scenario, path="", overrides=MappingProxyType({}))
    text = f"{'lockstep' if lockstep else 'offline'}\n{resolved!r}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _then(overrides: dict[str, Any], later: Mapping[str, Any]) -> dict[str, Any]:
    """`later` applied after `overrides`: a key given again moves to the end, so it is applied last."""
    for key, value in later.items():
        overrides.pop(key, None)
        overrides[key] = value
    return overrides


def _group_cells(campaign: Campaign, group: Group, group_index: int):
    """(params, overrides, source of each override key) of every cell of `group`, in order."""
    rng = np.random.default_rng([campaign.seed, group_index])
    draws = [axis.draw(rng, group.samples) for axis in group.random]
    sources = {key: "[set]" for key in campaign.overrides}
    sources.update({key: f'group "{group.name}" set' for key in group.overrides})
    for levels in itertools.product(*(axis.levels for axis in group.axes)):
        for sample in range(group.samples):
            params: dict[str, Any] = {}
            overrides = _then(dict(campaign.overrides), group.overrides)
            source = dict(sources)
            for axis, level in zip(group.axes, levels):
                params[axis.name] = level.label
                _then(overrides, level.overrides)
                where = f'grid "{axis.name}"' if axis.keyed else f'grid "{axis.name}" level "{level.label}"'
                source.update(dict.fromkeys(level.overrides, where))
            for axis, values in zip(group.random, draws):
                params[axis.key] = values[sample]
                _then(overrides, {axis.key: values[sample]})
                source[axis.key] = f'random "{axis.key}" sample {sample}'
            yield params, overrides, source


def plan_campaign(campaign: Campaign, lockstep: bool = False) -> CampaignPlan:
    """Every cell of `campaign`, each validated by the scenario reader; a bad key is a ConfigError naming it."""
    base_data = read_scenario_data(campaign.base_path)
    cells: list[Cell] = []
    index_of: dict[str, int] = {}
    duplicates = 0
    for group_index, group in enumerate(campaign.groups):
        for params, overrides, source in _group_cells(campaign, group, group_index):
            try:
                scenario = resolve_scenario(base_data, campaign.base_path, overrides, origin="campaign")
            except OverrideError as exc:
                value = format_value(overrides[exc.override_key])
                raise ConfigError(f"{campaign.path}: {source[exc.override_key]}: {exc.override_key} = {value}",
                                  exc.problem, exc.hint or "check the key against docs/scenarios.md") from None
            cell_id = cell_id_of(scenario, lockstep)
            if cell_id in index_of:
                duplicates += 1
                first = cells[index_of[cell_id]]
                groups = first.groups + (group.name,) if group.name not in first.groups else first.groups
                cells[first.index] = dataclasses.replace(first, groups=groups,
                                                         params=MappingProxyType({**params, **first.params}))
                continue
            index_of[cell_id] = len(cells)
            cells.append(Cell(len(cells), cell_id, (group.name,), MappingProxyType(params),
                              MappingProxyType(overrides)))
    return CampaignPlan(campaign, base_data, lockstep, tuple(cells), duplicates)
