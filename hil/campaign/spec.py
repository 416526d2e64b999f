"""Campaign files (TOML): a base scenario, overrides for every cell, axis groups, and what the report shows.

    [campaign]  scenario = "../scenarios/speed-step.toml" (relative to this file), seed = 1, description
    [set]       dotted scenario key → value, applied to every cell
    [grid]      axes common to every group: "dotted.key" = [v1, v2, …]  (a key axis), or
                [grid.NAME] with LABEL = { "dotted.key" = v, … } per level  (a named axis)
    [random]    Monte Carlo axes common to every group: samples = N and
                "dotted.key" = { uniform = [lo, hi] } | { normal = [mean, std], min = …, max = … }
                | { integers = [lo, hi] } | { choice = [a, b, …] }
    [[group]]   name, set, grid, random: the group's own overrides and axes (none: one group "main")
    [report]    rank_by, worst, metrics, split_by, [[report.heatmap]] x, y, metric, facet, aggregate
    [tune]      the objective of `pmsm-bench tune` over these cells (hil.campaign.objective; checked here)

A group's cells are the full factorial of its grid axes (the common ones first, each in file order,
the last one varying fastest) × its `samples` Monte Carlo draws; the campaign's cells are the union
of its groups' cells.  docs/campaigns.md is the reference; every key is checked here, and the
cells' scenarios are checked by hil.campaign.cells before anything runs.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

import numpy as np

from hil.campaign.objective import TuneSpec, parse_tune
from hil.config.files import campaign_path
from hil.config.overrides import split_key
from hil.config.table import Table
from hil.errors import ConfigError

LAWS = ("uniform", "normal", "integers", "choice")
AGGREGATES = ("max", "mean", "min", "median")
IMPLICIT_GROUP = "main"


@dataclass(frozen=True)
class Level:
    """One level of an axis: its label in the results (the value itself for a key axis) and its overrides."""

    label: Any
    overrides: Mapping[str, Any]


@dataclass(frozen=True)
class Axis:
    """A grid axis: `name` is the dotted key (key axis) or the [grid.NAME] of a named axis."""

    name: str
    levels: tuple[Level, ...]
    keyed: bool


@dataclass(frozen=True)
class RandomAxis:
    """A Monte Carlo axis on one dotted key.

    uniform [a, b): U(a, b); normal: N(a, b²) clipped to [low, high]; integers: uniform on the
    integers a … b (both included); choice: one of `options`, equally likely.
    """

    key: str
    law: str
    a: float = 0.0
    b: float = 0.0
    low: float = -np.inf
    high: float = np.inf
    options: tuple = ()

    def draw(self, rng: np.random.Generator, n: int) -> list:
        """n draws as plain Python values (floats, ints or the options themselves)."""
        if self.law == "uniform":
            return [float(x) for x in rng.uniform(self.a, self.b, n)]
        if self.law == "normal":
            return [float(x) for x in np.clip(rng.normal(self.a, self.b, n), self.low, self.high)]
        if self.law == "integers":
            return [int(x) for x in rng.integers(int(self.a), int(self.b), n, endpoint=True)]
        return [self.options[int(i)] for i in rng.integers(0, len(self.options), n)]


@dataclass(frozen=True)
class Group:
    name: str
    overrides: Mapping[str, Any]
    axes: tuple[Axis, ...]
    random: tuple[RandomAxis, ...]
    samples: int


@dataclass(frozen=True)
class Heatmap:
    """A heat-map of `metric` over axes `x` and `y` (one panel per `facet` value), `aggregate` over the rest."""

    x: str
    y: str
    metric: str
    facet: str | None
    aggregate: str


@dataclass(frozen=True)
class ReportSpec:
    rank_by: str
    worst: int
    metrics: tuple[str, ...]
    split_by: str | None
    heatmaps: tuple[Heatmap, ...]


@dataclass(frozen=True)
class Campaign:
    path: str
    description: str
    base_path: str
    seed: int
    overrides: Mapping[str, Any]
    groups: tuple[Group, ...]
    report: ReportSpec
    #: the [tune] table, None when the file has none
    tune: TuneSpec | None = None

    def with_set(self, extra: Mapping[str, Any]) -> Campaign:
        """This campaign with `extra` applied after its [set] (a key given again moves to the end, so it is applied
        last), before every group's set and axis: `campaign --set`, and the gains of a `tune` trial."""
        merged = {key: value for key, value in self.overrides.items() if key not in extra} | dict(extra)
        return dataclasses.replace(self, overrides=MappingProxyType(merged))

    @property
    def axis_names(self) -> tuple[str, ...]:
        """Every grid and random axis of every group, in first-appearance order (the result columns)."""
        names: dict[str, None] = {}
        for group in self.groups:
            names.update(dict.fromkeys(a.name for a in group.axes))
            names.update(dict.fromkeys(r.key for r in group.random))
        return tuple(names)


def _quoted(prefix: str, key: str) -> str:
    return f'{prefix}."{key}"' if "." in key else f"{prefix}.{key}"


def _overrides(table: Any, where: str) -> dict[str, Any]:
    """A table of dotted scenario key → value (keys checked for syntax; values by the scenario reader)."""
    if not isinstance(table, dict):
        raise ConfigError(where, f"must be a table of dotted scenario keys, got {table!r}")
    for key in table:
        split_key(key, _quoted(where, key))
    return dict(table)


def _axes(table: Any, where: str) -> list[Axis]:
    if not isinstance(table, dict):
        raise ConfigError(where, "must be a table of axes", 'e.g. "machine.deviation.J" = [0.8, 1.0, 1.2]')
    axes = []
    for name, spec in table.items():
        key_where = _quoted(where, name)
        if isinstance(spec, list):
            split_key(name, key_where)
            if not spec:
                raise ConfigError(key_where, "needs at least one value")
            axes.append(Axis(name, tuple(Level(v, {name: v}) for v in spec), keyed=True))
        elif isinstance(spec, dict):
            if not spec:
                raise ConfigError(key_where, "a named axis needs at least one level",
                                  'e.g. [grid.encoder] none = {} and "2048" = { "plant.sensors.encoder_counts" = 2048 }')
            levels = tuple(Level(label, _overrides(level, _quoted(key_where, label))) for label, level in spec.items())
            axes.append(Axis(name, levels, keyed=False))
        else:
            raise ConfigError(key_where, f"must be a list of values (a key axis) or a table of levels, got {spec!r}")
    return axes


def _random_axis(key: str, spec: Any, where: str) -> RandomAxis:
    split_key(key, where)
    t = Table(spec, where)
    laws = [law for law in LAWS if t.has(law)]
    if len(laws) != 1:
        raise ConfigError(where, "needs exactly one law", f"one of {', '.join(LAWS)}, e.g. {{ uniform = [0.8, 1.2] }}")
    law = laws[0]
    if law == "choice":
        options = t.raw("choice")
        if not isinstance(options, list) or not options:
            raise ConfigError(t.key("choice"), f"must be a non-empty list, got {options!r}")
        t.finish()
        return RandomAxis(key, law, options=tuple(options))
    values = t.numbers(law)
    if len(values) != 2:
        raise ConfigError(t.key(law), "needs two numbers", {"uniform": "[low, high]", "normal": "[mean, std]",
                                                            "integers": "[low, high], both included"}[law])
    a, b = values
    if law == "normal":
        if b < 0.0:
            raise ConfigError(t.key(law), f"std must be ≥ 0, got {b}")
        low, high = t.number("min", -np.inf), t.number("max", np.inf)
        if low > high:
            raise ConfigError(t.key("max"), f"must be ≥ min ({low})")
        t.finish()
        return RandomAxis(key, law, a, b, low, high)
    if b < a:
        raise ConfigError(t.key(law), f"needs low ≤ high, got [{a:g}, {b:g}]")
    if law == "integers" and not (a.is_integer() and b.is_integer()):
        raise ConfigError(t.key(law), f"needs two integers, got [{a:g}, {b:g}]")
    t.finish()
    return RandomAxis(key, law, a, b)


def _random(table: Any, where: str) -> tuple[int | None, dict[str, RandomAxis]]:
    if not isinstance(table, dict):
        raise ConfigError(where, "must be a table: samples = N and the random keys")
    samples = None
    axes = {}
    for key, spec in table.items():
        if key == "samples":
            if isinstance(spec, bool) or not isinstance(spec, int) or spec < 1:
                raise ConfigError(f"{where}.samples", f"must be an integer ≥ 1, got {spec!r}")
            samples = spec
        else:
            axes[key] = _random_axis(key, spec, _quoted(where, key))
    return samples, axes


def _group(name: str, overrides: dict, axes: list[Axis], random: tuple[int | None, dict[str, RandomAxis]],
           common: list[Axis], common_random: tuple[int | None, dict[str, RandomAxis]], where: str) -> Group:
    all_axes = common + axes
    seen: set[str] = set()
    for axis in all_axes:
        if axis.name in seen:
            raise ConfigError(_quoted(f"{where}.grid", axis.name), "is an axis twice (in [grid] and the group's grid)")
        seen.add(axis.name)
    samples = random[0] if random[0] is not None else common_random[0]
    draws = {**common_random[1], **random[1]}
    for key in draws:
        if key in seen:
            raise ConfigError(_quoted(f"{where}.random", key), "is both a grid axis and a random axis")
    if draws and samples is None:
        raise ConfigError(f"{where}.random", "has random keys but no samples", "add samples = N")
    if samples is not None and not draws:
        raise ConfigError(f"{where}.random.samples", "needs at least one random key",
                          'e.g. "run.seed" = { integers = [0, 1000000] } for noise replicates')
    return Group(name, overrides, tuple(all_axes), tuple(draws.values()), samples or 1)


def _report(t: Table, groups: tuple[Group, ...], metric_names: tuple[str, ...]) -> ReportSpec:
    grid_names = {a.name for g in groups for a in g.axes}
    axis_names = grid_names | {r.key for g in groups for r in g.random}

    def metric(value: Any, key: str) -> str:
        if value not in metric_names:
            raise ConfigError(key, f"unknown metric {value!r}", f"known: {', '.join(metric_names)}")
        return value

    def axis(value: Any, key: str, names: set[str] = axis_names, what: str = "an axis") -> str:
        if value not in names:
            raise ConfigError(key, f"{value!r} is not {what} of this campaign",
                              f"{what}s: {', '.join(sorted(names)) or 'none'}")
        return value

    def grid_axis(value: Any, key: str) -> str:
        return axis(value, key, grid_names, "a grid axis")

    rank_by = metric(t.raw("rank_by", "rmse_speed_vs_ref_true"), t.key("rank_by"))
    worst = t.integer("worst", 10, min_value=0)
    metrics = t.raw("metrics", ["rmse_speed_vs_ref_true", "load_peak_dev_true", "u_q_ac_rms", "torque_ripple_std",
                                "peak_abs_i_true"])
    if not isinstance(metrics, list) or not metrics:
        raise ConfigError(t.key("metrics"), "must be a non-empty list of metric names")
    metrics = tuple(metric(m, f"{t.key('metrics')}[{i}]") for i, m in enumerate(metrics))
    default_split = "run.controller" if "run.controller" in axis_names else None
    split_by = t.raw("split_by", default_split)
    if split_by is not None:
        split_by = axis(split_by, t.key("split_by"))
    maps = t.raw("heatmap", [])
    if not isinstance(maps, list):
        raise ConfigError(t.key("heatmap"), "must be an array of tables", "write each as [[report.heatmap]]")
    heatmaps = []
    for i, spec in enumerate(maps):
        h = Table(spec, f"{t.key('heatmap')}[{i}]")
        facet = h.raw("facet", None)
        heatmaps.append(Heatmap(grid_axis(h.raw("x"), h.key("x")), grid_axis(h.raw("y"), h.key("y")),
                                metric(h.raw("metric", rank_by), h.key("metric")),
                                None if facet is None else grid_axis(facet, h.key("facet")),
                                h.choice("aggregate", AGGREGATES, "max")))
        h.finish()
    t.finish()
    return ReportSpec(rank_by, worst, metrics, split_by, tuple(heatmaps))


def parse_campaign(data: dict[str, Any], path: str, metric_names: tuple[str, ...]) -> Campaign:
    """Validate campaign TOML data; `metric_names` are the result columns the report may name."""
    top = Table(data, "")
    head = top.sub("campaign")
    scenario = head.raw("scenario")
    if not isinstance(scenario, str):
        raise ConfigError(head.key("scenario"), f"must be the base scenario's path, got {scenario!r}")
    base = (Path(path).parent / scenario)
    if not base.is_file():
        raise ConfigError(head.key("scenario"), f"no such file: {base}", "the path is relative to the campaign file")
    description = head.raw("description", "")
    seed = head.integer("seed", 1, min_value=0)
    head.finish()
    overrides = _overrides(top.raw("set", {}), "set")
    common = _axes(top.raw("grid", {}), "grid")
    common_random = _random(top.raw("random", {}), "random")
    specs = top.raw("group", [])
    if not isinstance(specs, list):
        raise ConfigError("group", "must be an array of tables", "write each group as [[group]]")
    groups = []
    for i, spec in enumerate(specs):
        g = Table(spec, f"group[{i}]")
        name = g.raw("name")
        if not isinstance(name, str) or not name:
            raise ConfigError(g.key("name"), f"must be a non-empty string, got {name!r}")
        if any(other.name == name for other in groups):
            raise ConfigError(g.key("name"), f"{name!r} names two groups")
        where = f'group "{name}"'
        groups.append(_group(name, _overrides(g.raw("set", {}), f"{where}.set"), _axes(g.raw("grid", {}), f"{where}.grid"),
                             _random(g.raw("random", {}), f"{where}.random"), common, common_random, where))
        g.finish()
    if not groups:
        groups.append(_group(IMPLICIT_GROUP, {}, [], (None, {}), common, common_random, "campaign"))
    report = _report(top.sub("report"), tuple(groups), metric_names)
    tune_table = top.sub("tune")  # read even when absent: a misspelt [tunes] is named
    tune = parse_tune(tune_table) if top.has("tune") else None
    top.finish()
    return Campaign(path, str(description), str(base), seed, overrides, tuple(groups), report, tune)


def load_campaign(path: str | Path, metric_names: tuple[str, ...]) -> Campaign:
    """Read and validate a campaign file; errors name the file and the key."""
    p = campaign_path(path)
    try:
        data = tomllib.loads(p.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(p), f"not valid TOML: {exc}") from None
    try:
        return parse_campaign(data, str(p), metric_names)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc.key}", exc.problem, exc.hint) from None
