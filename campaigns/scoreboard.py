"""Scoreboard of issue #12: each candidate cell against the baseline cell of the same other axes.

    python campaigns/scoreboard.py RESULTS.parquet [--candidate backstepping] [--baseline cascade-pi] [--ties]
                                   [--baseline-results OTHER.parquet] [--split AXIS]

Pairs every cell of the candidate controller (`run.controller`) with the baseline's cell that has
the same group and the same value on every other axis, and checks, on the truth metrics:

- no_new_trip   the candidate does not trip where the baseline does not             (every cell)
- chatter       u_q_chatter_rms ≤ max(2 × baseline's, 2 V)                          (every cell)
- ripple        torque_ripple_std ≤ 2 × baseline's + 0.05 N·m                       (every cell)
- load_dip      load_dip_true ≤ baseline's                                          (≥ 80 % of cells)
- rmse          rmse_speed_true ≤ baseline's                                        (≥ 80 % of cells)
- dip_and_rmse  both of the last two in the same cell                               (≥ 80 % of cells)

and prints the pass rate of each, the verdict, and for every failing check the axis levels that
hold its failures.  `--baseline-results` takes the baseline's cells from another campaign of the same
matrix (campaigns/ablation.toml against campaigns/robustness.toml); `--split AXIS` scores every level
of AXIS (e.g. ablation.toml's `variant`) on its own, that axis left out of the pairing, and
`--candidate '*'` takes every controller but the baseline as the candidate.  `--ties` adds the rates of load_dip, rmse and dip_and_rmse with differences
within TIE_RELATIVE of the baseline's value plus TIE_ABSOLUTE_RAD_S counted as ties (held): without a
load the "dip" is the residual of an already settled run, a few 10⁻⁴ rad/s that both controllers
share to five digits.  The verdict is always the strict one.  Exit status 0 when every goal holds,
1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping, Sequence

CONTROLLER_AXIS = "run.controller"
CHATTER_FLOOR_V = 2.0
CHATTER_FACTOR = 2.0
RIPPLE_FACTOR = 2.0
RIPPLE_ALLOWANCE_NM = 0.05
MAJORITY = 0.8
#: --candidate '*': every controller but the baseline (with --split: each level's controller)
ANY_CANDIDATE = "*"
#: --ties: a difference below TIE_RELATIVE · |baseline| + TIE_ABSOLUTE_RAD_S is a tie [1, rad/s]
TIE_RELATIVE = 0.01
TIE_ABSOLUTE_RAD_S = 1e-3
#: the goals whose tie-aware rates --ties reports
TIE_GOALS = ("load_dip", "rmse", "dip_and_rmse")


@dataclass(frozen=True)
class Goal:
    """One check: its name, the share of cells it must hold in, and the test of one pair."""

    name: str
    required: float
    meaning: str


GOALS = (
    Goal("no_new_trip", 1.0, "no trip where the baseline does not trip"),
    Goal("chatter", 1.0, f"u_q_chatter_rms <= max({CHATTER_FACTOR:g} x baseline, {CHATTER_FLOOR_V:g} V)"),
    Goal("ripple", 1.0, f"torque_ripple_std <= {RIPPLE_FACTOR:g} x baseline + {RIPPLE_ALLOWANCE_NM:g} N·m"),
    Goal("load_dip", MAJORITY, "load_dip_true <= baseline"),
    Goal("rmse", MAJORITY, "rmse_speed_true <= baseline"),
    Goal("dip_and_rmse", MAJORITY, "load_dip_true and rmse_speed_true <= baseline in the same cell"),
)


def _value(row: Mapping, key: str) -> float:
    value = row.get(key)
    return math.nan if value is None else float(value)


def _le(a: float, b: float, tie: float = 0.0) -> bool:
    """a <= b + tie with a missing value (null: no load event, no window) on both sides counting as a tie."""
    if math.isnan(a) and math.isnan(b):
        return True
    return a <= b + tie


def _tie(b: float, ties: bool) -> float:
    return TIE_RELATIVE * abs(b) + TIE_ABSOLUTE_RAD_S if ties and math.isfinite(b) else 0.0


def check_pair(candidate: Mapping, baseline: Mapping, ties: bool = False) -> dict[str, bool]:
    """The checks of one candidate cell against its baseline cell (`ties`: see --ties)."""
    c_trip, b_trip = bool(candidate.get("tripped")), bool(baseline.get("tripped"))
    chatter_bound = max(CHATTER_FACTOR * _value(baseline, "u_q_chatter_rms"), CHATTER_FLOOR_V)
    ripple_bound = RIPPLE_FACTOR * _value(baseline, "torque_ripple_std") + RIPPLE_ALLOWANCE_NM
    base_dip, base_rmse = _value(baseline, "load_dip_true"), _value(baseline, "rmse_speed_true")
    dip = _le(_value(candidate, "load_dip_true"), base_dip, _tie(base_dip, ties))
    rmse = _le(_value(candidate, "rmse_speed_true"), base_rmse, _tie(base_rmse, ties))
    return {
        "no_new_trip": b_trip or not c_trip,
        "chatter": _le(_value(candidate, "u_q_chatter_rms"), chatter_bound),
        "ripple": _le(_value(candidate, "torque_ripple_std"), ripple_bound),
        "load_dip": dip,
        "rmse": rmse,
        "dip_and_rmse": dip and rmse,
    }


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
class Score:
    """Pass counts per goal over `pairs` cells, and the failing pairs per goal."""

    pairs: int
    passed: Mapping[str, int]
    failures: Mapping[str, list[tuple[Mapping, Mapping]]]

    def rate(self, goal: str) -> float:
        return self.passed[goal] / self.pairs if self.pairs else math.nan

    def holds(self, goal: Goal) -> bool:
        return self.pairs > 0 and self.rate(goal.name) >= goal.required

    @property
    def all_hold(self) -> bool:
        return all(self.holds(goal) for goal in GOALS)


def score(pairs: Sequence[tuple[Mapping, Mapping]], ties: bool = False) -> Score:
    passed = Counter({goal.name: 0 for goal in GOALS})
    failures: dict[str, list] = {goal.name: [] for goal in GOALS}
    for cand, base in pairs:
        for name, ok in check_pair(cand, base, ties).items():
            if ok:
                passed[name] += 1
            else:
                failures[name].append((cand, base))
    return Score(len(pairs), dict(passed), failures)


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


def report(result: Score, pairs: Sequence[tuple[Mapping, Mapping]], rows: Sequence[Mapping],
           candidate: str, baseline: str, with_ties: Score | None = None) -> str:
    axes = [a for a in axis_columns(rows) if a not in (CONTROLLER_AXIS, "group")]
    lines = [f"{candidate} vs {baseline}: {result.pairs} paired cells"]
    for goal in GOALS:
        rate = result.rate(goal.name)
        verdict = "PASS" if result.holds(goal) else "FAIL"
        lines.append(f"  {goal.name:<13} {100 * rate:6.1f} %  (need {100 * goal.required:.0f} %)  {verdict}  "
                     f"{goal.meaning}")
        if verdict == "FAIL":
            lines.append(f"  {'':<13} {len(result.failures[goal.name])} failing: "
                         f"{where(result.failures[goal.name], pairs, axes)}")
    if with_ties is not None:
        lines.append(f"  with ties (|difference| <= {100 * TIE_RELATIVE:g} % of the baseline + "
                     f"{TIE_ABSOLUTE_RAD_S:g} rad/s): " + ", ".join(
                         f"{name} {100 * with_ties.rate(name):.1f} %" for name in TIE_GOALS))
    lines.append("all goals hold" if result.all_hold else "some goals do not hold")
    return "\n".join(lines)


def read_rows(path: Path) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path, help="results.parquet of a campaign with both controllers")
    parser.add_argument("--candidate", default="backstepping")
    parser.add_argument("--baseline", default="cascade-pi")
    parser.add_argument("--ties", action="store_true", help="also report the tie-aware rates (module docstring)")
    parser.add_argument("--baseline-results", type=Path, help="the baseline's cells from this results.parquet")
    parser.add_argument("--split", metavar="AXIS", help="score every level of AXIS on its own")
    args = parser.parse_args(argv)
    if not args.results.is_file():
        print(f"scoreboard: no such file: {args.results}", file=sys.stderr)
        return 2
    for path in (args.results, args.baseline_results):
        if path is not None and not path.is_file():
            print(f"scoreboard: no such file: {path}", file=sys.stderr)
            return 2
    rows = read_rows(args.results)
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
        result = score(pairs)
        name = f"{args.candidate} [{args.split} = {level}]" if args.split else args.candidate
        print(report(result, pairs, subset, name, args.baseline, score(pairs, ties=True) if args.ties else None))
        all_hold = all_hold and result.all_hold
    if not scored:
        print(f"scoreboard: no {args.candidate} cell has a {args.baseline} cell of the same axes", file=sys.stderr)
        return 2
    return 0 if all_hold else 1


if __name__ == "__main__":
    sys.exit(main())
