"""`pmsm-bench tune CAMPAIGN --controller NAME --trials N`: tune a controller's gains on a campaign (docs/tuning.md).

Optuna's TPE, seeded (--seed), over the search space the controller's gains dataclass declares; each
trial runs every cell of the campaign with the trial's gains on the campaign engines (--workers,
--dask-local, --scheduler) and is scored by the campaign's [tune] objective (a trial in which a
cell trips, errors or breaks a drive-health bound loses).  The study lives in <out>/study.db
(SQLite): --resume continues it up to N trials without repeating a completed one, and the trials
are the same as an uninterrupted study's.  <out>/best.toml holds the best gains.

Exit status: 0 the study has its N trials; 2 bad input (nothing ran); 130 interrupted (continue
with --resume).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from hil.commands import options
from hil.commands.campaign import add_engine_arguments, engine_of
from hil.errors import ConfigError


def add_tune_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("campaign", help="campaign TOML file with a [tune] table, e.g. campaigns/train.toml")
    options.add_controller(p)
    p.add_argument("--trials", type=int, required=True, metavar="N",
                   help="trials the study should have (with --resume: in all, the completed ones counted)")
    p.add_argument("--seed", type=int, default=1, metavar="S", help="the sampler's seed (default 1; the campaign's "
                                                                    "own seed draws its cells)")
    p.add_argument("--out", metavar="DIR", help="directory for study.db, rows.jsonl, best.toml, summary.json "
                                               "(default runs/tune-<campaign>-<controller>-<time>)")
    p.add_argument("--resume", action="store_true", help="continue the study in --out")
    add_engine_arguments(p)
    options.add_no_progress(p)


def _optuna_present() -> None:
    try:
        import optuna  # noqa: F401
    except ImportError:
        raise ConfigError("tune", "needs Optuna, which is not installed", "pip install 'pmsm-bench[tune]'") from None


def _report(run, target) -> str:
    lines = [f"{target.controller} on {target.campaign.path}: {len(run.trials)} trials "
             f"({run.ran} run now, {len(target.cell_ids)} cells each), {run.wall_s:.1f} s"]
    ranked = sorted(run.trials, key=lambda t: (t.value, t.user_attrs["k"]))[:5]
    for t in ranked:
        terms = "  ".join(f"{m} {v:.4g}" for m, v in (t.user_attrs.get("objective") or {}).items() if v is not None)
        lose = t.user_attrs.get("losing_cells")
        state = t.user_attrs.get("invalid") or (f"{lose} cells lose" if lose else terms)
        gains = ", ".join(f"{name} = {value:.4g}" for name, value in t.params.items())
        lines.append(f"  k {t.user_attrs['k']:4d}  J = {t.value:<12.6g} {state}\n           {gains}")
    return "\n".join(lines)


def run_tune(args: argparse.Namespace) -> int:
    from hil.campaign.cell import METRICS
    from hil.campaign.engines import ProcessPool
    from hil.campaign.spec import load_campaign
    from hil.tuning.study import check_study_dir, run_study, set_flags
    from hil.tuning.trial import TuningTarget

    if args.controller is None:
        raise ConfigError("--controller", "tune needs the controller to tune", "e.g. --controller cascade-pi")
    if args.trials < 1:
        raise ConfigError("--trials", f"must be ≥ 1, got {args.trials}")
    if args.seed < 0:
        raise ConfigError("--seed", f"must be ≥ 0, got {args.seed}")
    if args.resume and not args.out:
        raise ConfigError("--resume", "continues the study in a folder, and none was given",
                          "add --out DIR, the folder of the interrupted study (its last line names it)")
    _optuna_present()
    target = TuningTarget.of(load_campaign(args.campaign, METRICS), args.controller)
    out = Path(args.out) if args.out else Path("runs") / (f"tune-{Path(args.campaign).stem}-{target.section}-"
                                                         f"{time.strftime('%Y%m%d-%H%M%S')}")
    check_study_dir(out, args.resume)
    engine = engine_of(args)
    try:
        print(f"tune: {target.controller}, {len(target.space)} gains, {len(target.cell_ids)} cells per trial on "
              f"{engine.label} -> {out}", file=sys.stderr)
        if isinstance(engine, ProcessPool):
            target.warm_up()
        run = run_study(target, engine, out, args.trials, args.seed, resume=args.resume, progress=not args.no_progress)
    finally:
        engine.close()
    print(_report(run, target))
    print(f"study: {run.files['study']}  best: {run.files.get('best', '-')}  summary: {run.files['summary']}")
    if run.best is not None:
        print(f"the best gains on another campaign: pmsm-bench campaign CAMPAIGN {set_flags(target, run.best.params)}")
    if run.interrupted:
        print(f"tune: interrupted; {len(run.trials)} of {args.trials} trials complete. Continue with: pmsm-bench tune "
              f"{args.campaign} --controller {args.controller} --trials {args.trials} --seed {args.seed} --out {out} "
              "--resume", file=sys.stderr)
        return 130
    return 0
