"""Scoreboard of a campaign: each candidate cell against the baseline cell of the same other axes.

    python campaigns/scoreboard.py RESULTS.parquet [--goals campaigns/goals.toml] [--candidate backstepping]
                                   [--baseline cascade-pi] [--baseline-results OTHER.parquet] [--split AXIS]
    python campaigns/scoreboard.py RESULTS.parquet --contest [--goals …]

Pairs every cell of the candidate controller (`run.controller`) with the baseline's cell that has the
same group and the same value on every other axis, and scores the pairs against the goals of a TOML
file (default campaigns/goals.toml; its header documents the kinds).  Each goal names its metric and
that metric's direction ("lower" or "higher" is better).  The outcome of one goal in one pair is

    win / tie / loss   (kind "win": a difference within relative·|baseline| + absolute is a tie)
    held / failed      (kinds "bound", "no_new_trip", "all")
    undefined          the metric is null on either side (no load, no steady window, a cell that errored)

A goal's rate is the share of its *defined* pairs where it held (win, tie or held), printed with a
bootstrap 95 % interval (the defined pairs resampled with replacement); undefined pairs are counted
and printed, never as ties and never as passes.  A goal holds when its rate reaches `required`; a
goal with no defined pair is reported undefined and does not decide.  `--baseline-results` takes
the baseline's cells from another campaign of the same matrix (campaigns/ablation.toml against
campaigns/robustness.toml); `--split AXIS` scores every level of AXIS on its own, that axis left out
of the pairing, and `--candidate '*'` takes every controller but the baseline as the candidate.
Exit status 0 when every defined goal holds, 1 otherwise, 2 on bad input (a missing file, a goals
file with an unknown key or metric).

`--contest` (campaigns/test.toml, issue #24) prints instead, for every controller of the results: its
cells, trips, errors, oscillating cells (a limit-cycle amplitude above its drive-health bound on the
default machine), its largest peak current against the trip and the cells above 90 % of it, and the
median / 90th percentile / max of the CONTEST_METRICS; then for every pair of controllers and every
`win` goal, the share of the defined paired cells where each side is better and where they tie, each
with its bootstrap 95 % interval.  Exit status 0 when no controller trips, errors, oscillates or
passes 90 % of the trip in any cell, 1 otherwise.
"""

from __future__ import annotations

import argparse
import math
import sys
import tomllib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np

CONTROLLER_AXIS = "run.controller"
#: --candidate '*': every controller but the baseline (with --split: each level's controller)
ANY_CANDIDATE = "*"
DEFAULT_GOALS = Path(__file__).resolve().parent / "goals.toml"
#: the drive-health criteria the contest counts oscillations by → the metric each bounds
CRITERIA_OF = {"max_u_q_limit_cycle_amplitude": "u_q_limit_cycle_amplitude",
               "max_torque_limit_cycle_amplitude": "torque_limit_cycle_amplitude"}
KINDS = ("no_new_trip", "bound", "win", "all")
DIRECTIONS = ("lower", "higher")
HELD = ("win", "tie", "held")
OUTCOMES = ("win", "tie", "loss", "held", "failed", "undefined")


class GoalsError(ValueError):
    """A goals file that cannot be used; the message names the file and the key."""


@dataclass(frozen=True)
class Goal:
    """One goal of a goals file (its header documents the keys)."""

    name: str
    kind: str
    required: float
    metric: str = ""
    direction: str = "lower"
    factor: float = 1.0
    allowance: float = 0.0
    absolute: float = 0.0
    of: tuple[str, ...] = ()

    @property
    def meaning(self) -> str:
        better = "<=" if self.direction == "lower" else ">="
        if self.kind == "no_new_trip":
            return "no trip where the baseline does not trip"
        if self.kind == "bound":
            return f"{self.metric} {better} {self.factor:g} x baseline + {self.allowance:g}"
        if self.kind == "win":
            return f"{self.metric} {better} baseline ({self.direction} is better; tie within the tolerance + {self.absolute:g})"
        return "all of " + ", ".join(self.of) + " in the same cell"


@dataclass(frozen=True)
class Goals:
    """The goals, the tie tolerance (relative part) and the bootstrap's resamples and seed."""

    goals: tuple[Goal, ...]
    relative: float = 0.01
    resamples: int = 2000
    seed: int = 17
    path: str = ""


_GOAL_KEYS = {"name", "kind", "required", "metric", "direction", "factor", "allowance", "absolute", "of"}


def load_goals(path: Path, metrics: Iterable[str] | None = None) -> Goals:
    """Read and check a goals file; `metrics`: the metric names a goal may use (default hil.campaign.cell.METRICS)."""
    if metrics is None:
        from hil.campaign.cell import METRICS as metrics
    known = set(metrics)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise GoalsError(f"{path}: cannot read goals: {exc}") from exc
    unknown_top = set(data) - {"tolerance", "goal"}
    if unknown_top:
        raise GoalsError(f"{path}: unknown section {sorted(unknown_top)[0]!r} (use [tolerance] and [[goal]])")
    tol = data.get("tolerance", {})
    bad_tol = set(tol) - {"relative", "bootstrap_resamples", "bootstrap_seed"}
    if bad_tol:
        raise GoalsError(f"{path}: tolerance.{sorted(bad_tol)[0]}: unknown key")
    goals: list[Goal] = []
    for i, g in enumerate(data.get("goal", [])):
        where = f"{path}: goal[{i}]" + (f" ({g['name']})" if "name" in g else "")
        extra = set(g) - _GOAL_KEYS
        if extra:
            raise GoalsError(f"{where}.{sorted(extra)[0]}: unknown key (known: {', '.join(sorted(_GOAL_KEYS))})")
        if "name" not in g or "kind" not in g or "required" not in g:
            raise GoalsError(f"{where}: needs name, kind and required")
        if g["kind"] not in KINDS:
            raise GoalsError(f"{where}.kind: {g['kind']!r} is not one of {', '.join(KINDS)}")
        if g["kind"] != "all":
            if g.get("metric") not in known:
                raise GoalsError(f"{where}.metric: {g.get('metric')!r} is not a campaign metric")
            if g.get("direction") not in DIRECTIONS:
                raise GoalsError(f"{where}.direction: must be declared, one of {', '.join(DIRECTIONS)}")
        of = tuple(g.get("of", ()))
        names = {goal.name for goal in goals}
        if g["kind"] == "all" and (not of or not set(of) <= names):
            raise GoalsError(f"{where}.of: must name goals defined above it, got {list(of)}")
        if not 0.0 <= float(g["required"]) <= 1.0:
            raise GoalsError(f"{where}.required: a share in 0 … 1, got {g['required']!r}")
        goals.append(Goal(name=g["name"], kind=g["kind"], required=float(g["required"]), metric=g.get("metric", ""),
                          direction=g.get("direction", "lower"), factor=float(g.get("factor", 1.0)),
                          allowance=float(g.get("allowance", 0.0)), absolute=float(g.get("absolute", 0.0)), of=of))
    if not goals:
        raise GoalsError(f"{path}: no [[goal]]")
    return Goals(tuple(goals), float(tol.get("relative", 0.01)), int(tol.get("bootstrap_resamples", 2000)),
                 int(tol.get("bootstrap_seed", 17)), str(path))


def _value(row: Mapping, key: str) -> float:
    value = row.get(key)
    return math.nan if value is None else float(value)


def _outcome(goal: Goal, candidate: Mapping, baseline: Mapping, relative: float, done: Mapping[str, str]) -> str:
    if goal.kind == "all":
        parts = [done[name] for name in goal.of]
        if "undefined" in parts:
            return "undefined"
        return "held" if all(p in HELD for p in parts) else "failed"
    if goal.kind == "no_new_trip":
        if candidate.get("tripped") is None or baseline.get("tripped") is None:
            return "undefined"
        return "held" if bool(baseline["tripped"]) or not bool(candidate["tripped"]) else "failed"
    c, b = _value(candidate, goal.metric), _value(baseline, goal.metric)
    if math.isnan(c) or math.isnan(b):
        return "undefined"
    sign = 1.0 if goal.direction == "lower" else -1.0
    if goal.kind == "bound":
        bound = goal.factor * b + sign * goal.allowance
        return "held" if sign * (c - bound) <= 0.0 else "failed"
    tie = relative * abs(b) + goal.absolute
    difference = sign * (c - b)   # > 0: the candidate is worse
    if abs(c - b) <= tie:
        return "tie"
    return "win" if difference < 0.0 else "loss"


def check_pair(candidate: Mapping, baseline: Mapping, goals: Goals) -> dict[str, str]:
    """The outcome (OUTCOMES) of every goal for one candidate cell against its baseline cell."""
    done: dict[str, str] = {}
    for goal in goals.goals:
        done[goal.name] = _outcome(goal, candidate, baseline, goals.relative, done)
    return done


def axis_columns(rows: Sequence[Mapping]) -> list[str]:
    """The axis columns of result rows: everything that is neither a metric, timing nor bookkeeping
    (hil/campaign/store.py), `group` counted as an axis (a cell pairs with one of its own group)."""
    from hil.campaign.cell import METRICS, TIMING_COLUMNS
    from hil.campaign.store import BOOKKEEPING_COLUMNS

    not_axes = {*BOOKKEEPING_COLUMNS, *METRICS, *TIMING_COLUMNS} - {"group"}
    names = dict.fromkeys(k for row in rows for k in row)
    return [k for k in names if k not in not_axes]


def _key(row: Mapping, axes: Iterable[str]) -> tuple:
    out = []
    for axis in axes:
        value = row.get(axis)
        out.append(None if value is None or (isinstance(value, float) and math.isnan(value)) else value)
    return tuple(out)


def pair_cells(rows: Sequence[Mapping], candidate: str, baseline: str, baseline_rows: Sequence[Mapping] | None = None,
               ignore: Sequence[str] = ()) -> list[tuple[Mapping, Mapping]]:
    """(candidate row, baseline row) for every candidate cell that has a baseline cell of the same other axes.

    The baseline's cells come from `baseline_rows` (default: `rows`); the axes in `ignore` and the
    group are left out of the pairing when the baseline comes from another campaign.
    """
    skip = {CONTROLLER_AXIS, *ignore} | ({"group"} if baseline_rows is not None else set())
    baseline_rows = rows if baseline_rows is None else baseline_rows
    axes = [a for a in axis_columns(rows) if a not in skip]
    base = {_key(r, axes): r for r in baseline_rows if r.get(CONTROLLER_AXIS) == baseline}
    return [(r, base[_key(r, axes)]) for r in rows
            if (r.get(CONTROLLER_AXIS) == candidate or candidate == ANY_CANDIDATE and r.get(CONTROLLER_AXIS) != baseline)
            and _key(r, axes) in base]


@dataclass(frozen=True)
class GoalScore:
    """One goal over the pairs: the count of each outcome, the held rate of the defined pairs and its 95 % interval."""

    goal: Goal
    counts: Mapping[str, int]
    rate: float
    low: float
    high: float
    failing: list = field(default_factory=list)

    @property
    def defined(self) -> int:
        return sum(n for outcome, n in self.counts.items() if outcome != "undefined")

    @property
    def holds(self) -> bool | None:
        """True / False, or None: no defined pair (the goal does not decide)."""
        return None if self.defined == 0 else self.rate >= self.goal.required


def bootstrap_interval(held: np.ndarray, resamples: int, seed: int) -> tuple[float, float]:
    """The 2.5 and 97.5 percentiles of the held share over `resamples` resamples (with replacement) of `held`."""
    rng = np.random.default_rng(seed)
    shares = rng.choice(held, size=(resamples, held.size), replace=True).mean(axis=1)
    return float(np.percentile(shares, 2.5)), float(np.percentile(shares, 97.5))


@dataclass(frozen=True)
class Score:
    pairs: int
    goals: tuple[GoalScore, ...]

    def of(self, name: str) -> GoalScore:
        return next(g for g in self.goals if g.goal.name == name)

    @property
    def all_hold(self) -> bool:
        return all(g.holds is not False for g in self.goals) and any(g.holds for g in self.goals)


def score(pairs: Sequence[tuple[Mapping, Mapping]], goals: Goals) -> Score:
    outcomes = [check_pair(c, b, goals) for c, b in pairs]
    scored = []
    for goal in goals.goals:
        column = [o[goal.name] for o in outcomes]
        counts = Counter({name: 0 for name in OUTCOMES})
        counts.update(column)
        held = np.array([o in HELD for o in column if o != "undefined"], dtype=float)
        if held.size:
            rate = float(held.mean())
            low, high = bootstrap_interval(held, goals.resamples, goals.seed)
        else:
            rate = low = high = math.nan
        failing = [pair for pair, o in zip(pairs, column) if o in ("loss", "failed")]
        scored.append(GoalScore(goal, dict(counts), rate, low, high, failing))
    return Score(len(pairs), tuple(scored))


def where(failures: Sequence[tuple[Mapping, Mapping]], everything: Sequence[tuple[Mapping, Mapping]],
          axes: Sequence[str], top: int = 3) -> str:
    """The axis levels over-represented among failing cells, e.g. 'encoder=2048 (41/60 failing, 33 % of all)'.

    For each axis the most common level among the failures, ranked by how much more often it occurs
    there than among all paired cells; axes with one level only are left out.
    """
    parts = []
    for axis in axes:
        overall = Counter(str(c.get(axis)) for c, _ in everything)
        if len(overall) < 2:
            continue
        level, n = Counter(str(c.get(axis)) for c, _ in failures).most_common(1)[0]
        share, base = n / len(failures), overall[level] / len(everything)
        parts.append((share / base, f"{axis}={level} ({n}/{len(failures)} failing, {100 * base:.0f} % of all)"))
    parts.sort(key=lambda p: -p[0])
    return "; ".join(p for _, p in parts[:top])


def _counts(g: GoalScore) -> str:
    kinds = ("win", "tie", "loss") if g.goal.kind == "win" else ("held", "failed")
    return ", ".join(f"{k} {g.counts[k]}" for k in kinds) + f", undefined {g.counts['undefined']}"


def report(result: Score, pairs: Sequence[tuple[Mapping, Mapping]], rows: Sequence[Mapping],
           candidate: str, baseline: str, goals: Goals) -> str:
    axes = [a for a in axis_columns(rows) if a not in (CONTROLLER_AXIS, "group")]
    lines = [f"{candidate} vs {baseline}: {result.pairs} paired cells (goals {goals.path}; ties within "
             f"{100 * goals.relative:g} % of the baseline + each goal's absolute tolerance; 95 % bootstrap intervals)"]
    for g in result.goals:
        if g.holds is None:
            lines.append(f"  {g.goal.name:<15} undefined in every cell ({g.counts['undefined']})  {g.goal.meaning}")
            continue
        verdict = "PASS" if g.holds else "FAIL"
        lines.append(f"  {g.goal.name:<15} {100 * g.rate:5.1f} % [{100 * g.low:5.1f}, {100 * g.high:5.1f}] "
                     f"(need {100 * g.goal.required:.0f} %)  {verdict}  {_counts(g)}  {g.goal.meaning}")
        if not g.holds and g.failing:
            lines.append(f"  {'':<15} {len(g.failing)} failing: {where(g.failing, pairs, axes)}")
    lines.append("all goals hold" if result.all_hold else "some goals do not hold")
    return "\n".join(lines)


#: the contest's per-controller metric table (median, 90th percentile and max over the cells that define each)
CONTEST_METRICS = ("rmse_speed_vs_ref_true", "rmse_speed_vs_sp_true", "load_peak_dev_true", "load_residual_true",
                   "u_q_ac_rms", "torque_ripple_std", "peak_i_over_trip_true")
#: the share of the trip current the contest counts cells above (issue #24: no cell above 90 %)
TRIP_MARGIN = 0.9


def _health(rows: Sequence[Mapping], bounds: Mapping[str, float]) -> tuple[str, bool]:
    """cells, trips, errors, oscillating cells (a limit-cycle bound broken), peak current against the trip; and
    whether the controller is clean (none of them, no cell above TRIP_MARGIN)."""
    ok = [r for r in rows if r.get("status") != "error"]
    oscillating = sum(1 for r in ok if any((r.get(m) or 0.0) > bounds[m] for m in
                                           ("u_q_limit_cycle_amplitude", "torque_limit_cycle_amplitude")))
    peaks = [r["peak_i_over_trip_true"] for r in ok if r.get("peak_i_over_trip_true") is not None]
    over = sum(1 for p in peaks if p > TRIP_MARGIN)
    tripped = sum(1 for r in ok if r.get("tripped"))
    text = (f"{len(rows)} cells: {tripped} tripped, {len(rows) - len(ok)} errors, {oscillating} oscillating, "
            f"peak current max {max(peaks, default=math.nan):.2f} of the trip, {over} cells above {TRIP_MARGIN:g}")
    return text, tripped + (len(rows) - len(ok)) + oscillating + over == 0


def _percentiles(rows: Sequence[Mapping], metric: str) -> str:
    values = np.array([r[metric] for r in rows if r.get(metric) is not None], dtype=float)
    if not values.size:
        return f"{metric:<32} undefined"
    return (f"{metric:<32} median {np.median(values):9.4g}  p90 {np.percentile(values, 90):9.4g}  "
            f"max {values.max():9.4g}  ({values.size} cells)")


def contest_report(rows: Sequence[Mapping], goals: Goals, bounds: Mapping[str, float]) -> tuple[str, bool]:
    """Every controller's health and metrics, then every pair of controllers on each `win` goal: the share of the
    defined paired cells each side is better in (ties apart), with bootstrap 95 % intervals; and whether every
    controller is clean (no trip, error, oscillation or cell above TRIP_MARGIN of the trip)."""
    controllers = list(dict.fromkeys(r.get(CONTROLLER_AXIS) for r in rows))
    lines = [f"contest of {', '.join(map(str, controllers))} ({goals.path}; 95 % bootstrap intervals, "
             f"{goals.resamples} resamples)"]
    clean = True
    for name in controllers:
        own = [r for r in rows if r.get(CONTROLLER_AXIS) == name]
        text, own_clean = _health(own, bounds)
        clean = clean and own_clean
        lines.append(f"{name}: {text}")
        lines += [f"  {_percentiles(own, metric)}" for metric in CONTEST_METRICS]
    wins = [g for g in goals.goals if g.kind == "win"]
    for i, a in enumerate(controllers):
        for b in controllers[i + 1:]:
            pairs = pair_cells(rows, a, b)
            lines.append(f"{a} vs {b}: {len(pairs)} paired cells")
            outcomes = [check_pair(c, d, goals) for c, d in pairs]
            for goal in wins:
                column = [o[goal.name] for o in outcomes if o[goal.name] != "undefined"]
                if not column:
                    lines.append(f"  {goal.metric:<24} undefined in every pair")
                    continue
                shares = []
                for outcome in ("win", "tie", "loss"):
                    held = np.array([o == outcome for o in column], dtype=float)
                    low, high = bootstrap_interval(held, goals.resamples, goals.seed)
                    shares.append(f"{100 * held.mean():5.1f} % [{100 * low:5.1f}, {100 * high:5.1f}]")
                lines.append(f"  {goal.metric:<24} {a} better {shares[0]}  tie {shares[1]}  {b} better {shares[2]}  "
                             f"({len(column)} defined)")
    return "\n".join(lines), clean


def read_rows(path: Path) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="results.parquet of a campaign with both controllers")
    parser.add_argument("--goals", type=Path, default=DEFAULT_GOALS, help="the goals file (default campaigns/goals.toml)")
    parser.add_argument("--candidate", default="backstepping")
    parser.add_argument("--baseline", default="cascade-pi")
    parser.add_argument("--baseline-results", type=Path, help="the baseline's cells from this results.parquet")
    parser.add_argument("--split", metavar="AXIS", help="score every level of AXIS on its own")
    parser.add_argument("--contest", action="store_true",
                        help="the contest report instead: every controller's health and metrics, every pair's win rates")
    args = parser.parse_args(argv)
    for path in (args.results, args.baseline_results, args.goals):
        if path is not None and not path.is_file():
            print(f"scoreboard: no such file: {path}", file=sys.stderr)
            return 2
    try:
        goals = load_goals(args.goals)
    except GoalsError as exc:
        print(f"scoreboard: {exc}", file=sys.stderr)
        return 2
    rows = read_rows(args.results)
    if args.contest:
        from hil.results.verdict import drive_health_criteria
        from plant_emulator.params import default_pmsm

        bounds = {CRITERIA_OF[k]: v for k, v in drive_health_criteria(default_pmsm()).items() if k in CRITERIA_OF}
        text, clean = contest_report(rows, goals, bounds)
        print(text)
        return 0 if clean else 1
    baseline_rows = read_rows(args.baseline_results) if args.baseline_results else None
    levels = list(dict.fromkeys(r.get(args.split) for r in rows)) if args.split else [None]
    ignore = [args.split] if args.split else []
    scored = 0
    all_hold = True
    for level in levels:
        subset = [r for r in rows if r.get(args.split) == level] if args.split else rows
        pairs = pair_cells(subset, args.candidate, args.baseline, baseline_rows, ignore)
        if not pairs:
            continue
        scored += 1
        result = score(pairs, goals)
        name = f"{args.candidate} [{args.split} = {level}]" if args.split else args.candidate
        print(report(result, pairs, subset, name, args.baseline, goals))
        all_hold = all_hold and result.all_hold
    if not scored:
        print(f"scoreboard: no {args.candidate} cell has a {args.baseline} cell of the same axes", file=sys.stderr)
        return 2
    return 0 if all_hold else 1


if __name__ == "__main__":
    sys.exit(main())
