"""A tuning study: Optuna's TPE over a controller's search space, stored in SQLite, resumable, reproducible.

<out>/study.db     the Optuna study (`optuna.load_study(study_name="tune", storage="sqlite:///<out>/study.db")`,
                   optuna-dashboard): one COMPLETE trial per evaluation, user attributes k, sampler_seed,
                   gains (complete), objective (each term's aggregate), losing_cells, losing, cpu_s
<out>/rows.jsonl   every cell of every trial (columns `trial` = k and `gain.<name>`)
<out>/best.toml    the best trial's tuned gains as a [controller.<section>] table
<out>/summary.json trials, the best one, CPU per trial

Reproducible and resumable by construction: the k-th evaluation (k = the number of COMPLETE trials
before it) is asked from a fresh TPESampler seeded with SeedSequence([seed, k]), and TPE reads only
the COMPLETE trials.  So evaluation k depends on the seed and on evaluations 0 … k−1 only, whatever
happened in between: a trial cut off by Ctrl-C or SIGTERM is marked FAIL at once, one cut off by
kill -9 is left RUNNING and marked FAIL when the study resumes, and in both cases evaluation k is
asked again with the same seed and the same history, so it gets the same gains (and its finished
cells are not run again: hil.tuning.trial).  An interrupted study resumed gives the same trials as an
uninterrupted one.  With [tune] baseline = true, evaluation 0 is the controller's own gains (those
inside the space; the others drawn).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil.errors import ConfigError
from hil.tuning.space import distributions
from hil.tuning.trial import TrialRows, TuningTarget, run_trial

STUDY_FILE = "study.db"
STUDY_NAME = "tune"
BEST_FILE = "best.toml"
SUMMARY_FILE = "summary.json"


def sampler_seed(seed: int, k: int) -> int:
    """The seed of the sampler that asks evaluation k of a study seeded `seed`."""
    return int(np.random.SeedSequence([seed, k]).generate_state(1)[0])


def _sampler(target: TuningTarget, seed: int, k: int):
    from optuna.exceptions import ExperimentalWarning
    from optuna.samplers import PartialFixedSampler, TPESampler

    spec = target.campaign.tune
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ExperimentalWarning)
        tpe = TPESampler(seed=sampler_seed(seed, k), n_startup_trials=spec.startup_trials, multivariate=True,
                         constant_liar=False)
        if k == 0 and spec.baseline:
            own = {d.name: target.own_gains[d.name] for d in target.space if d.contains(target.own_gains[d.name])}
            if own:
                return PartialFixedSampler(own, tpe)
    return tpe


def _identity(target: TuningTarget, seed: int) -> dict[str, Any]:
    """What a study is of: resuming it with anything else would mix two studies."""
    cells = hashlib.sha256("\n".join(target.cell_ids).encode()).hexdigest()[:16]
    return {"campaign": target.campaign.path, "controller": target.controller, "seed": seed, "cells": cells,
            "space": [[d.name, d.low, d.high, "log" if d.log else "linear"] for d in target.space]}


def check_study_dir(out: Path, resume: bool) -> None:
    """--out holds a study exactly when --resume says so (ConfigError otherwise)."""
    db = out / STUDY_FILE
    if db.exists() and not resume:
        raise ConfigError("--out", f"{out} already holds a study ({db})",
                          "pass --resume to continue it, or choose another --out")
    if resume and not db.exists():
        raise ConfigError("--resume", f"no study to continue in {out} ({db} does not exist)", "drop --resume to start one")


def _open(out: Path, identity: dict[str, Any], resume: bool):
    """The study in `out` and its SQLite storage (RDBStorage: the run's interrupt path closes its session)."""
    import optuna

    check_study_dir(out, resume)
    db = out / STUDY_FILE
    out.mkdir(parents=True, exist_ok=True)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    storage = optuna.storages.RDBStorage(f"sqlite:///{db}")
    study = optuna.create_study(storage=storage, study_name=STUDY_NAME, direction="minimize", load_if_exists=True)
    stored = study.user_attrs.get("identity")
    if stored is None:
        study.set_user_attr("identity", identity)
    else:
        for key, value in identity.items():
            if stored.get(key) != value:
                raise ConfigError("--resume", f"the study in {out} has {key} = {stored.get(key)!r}, this command "
                                              f"{value!r}", "resume it with its own campaign, controller and seed")
    return study, storage


def _completed(study) -> list:
    from optuna.trial import TrialState

    return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))


def _attrs(result, k: int, seed: int) -> dict[str, Any]:
    attrs: dict[str, Any] = {"k": k, "sampler_seed": sampler_seed(seed, k), "gains": dict(result.gains),
                             "ran": result.ran, "cpu_s": result.cpu_s}
    if result.invalid is not None:
        attrs["invalid"] = result.invalid
    if result.score is not None:
        attrs["objective"] = dict(result.score.aggregates)
        attrs["cells"] = result.score.cells
        attrs["losing_cells"] = len(result.score.losing)
        attrs["losing"] = [f"cell {i}: {'; '.join(why)}" for i, why in list(result.score.losing.items())[:3]]
    return attrs


@dataclass
class StudyRun:
    """What a `tune` run left: the study's COMPLETE trials (in k order), what ran now, files."""

    trials: list
    ran: int
    interrupted: bool
    wall_s: float
    files: dict[str, Path]

    @property
    def best(self):
        return min(self.trials, key=lambda t: (t.value, t.user_attrs["k"])) if self.trials else None


def _line(k: int, total: int, result, best) -> str:
    if result.invalid is not None:
        what = f"invalid gains ({result.invalid})"
    else:
        lose = len(result.score.losing)
        what = f"J = {result.value:.6g}  ({lose}/{result.score.cells} cells lose)"
    return (f"tune: {k + 1}/{total}  {what}  best {best.value:.6g} (k {best.user_attrs['k']})  "
            f"{result.ran} cells, {result.cpu_s:.2f} CPU s")


def run_study(target: TuningTarget, engine, out: Path, trials: int, seed: int, *, resume: bool = False,
              progress: bool = True) -> StudyRun:
    """Evaluate until the study in `out` has `trials` COMPLETE trials (see the module docstring)."""
    from optuna.trial import TrialState

    start = time.perf_counter()
    study, storage = _open(out, _identity(target, seed), resume)
    for stale in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        study.tell(stale.number, state=TrialState.FAIL)  # cut off by kill -9: asked again below, same gains
    store = TrialRows(out, resume=True)
    dists = distributions(target.space)
    k = len(_completed(study))
    ran = 0
    interrupted = False
    trial = None
    try:
        while k < trials:
            study.sampler = _sampler(target, seed, k)
            trial = study.ask(dists)
            result = run_trial(target, trial.params, k, engine, store)
            if result.interrupted:
                interrupted = True
                break
            for key, value in _attrs(result, k, seed).items():
                trial.set_user_attr(key, value)
            study.tell(trial, result.value)
            trial = None
            ran += 1
            k += 1
            if progress:
                best = min(_completed(study), key=lambda t: (t.value, t.user_attrs["k"]))
                print(_line(k - 1, trials, result, best), file=sys.stderr, flush=True)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        # a Ctrl-C/SIGTERM raised inside a storage call (ask, tell) is no Exception, which Optuna's session rolls
        # back on: close it (a rollback) before the FAILs below write. The SIGTERM resume test once died there with
        # "database is locked" (fresh-clone CI of 6f6a789); an interrupt injected into the session's commit did
        # not reproduce it, so this is the one cause found, not a proven one
        storage.remove_session()
        if trial is not None:
            study.tell(trial, state=TrialState.FAIL, skip_if_finished=True)
        for cut in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
            study.tell(cut.number, state=TrialState.FAIL)  # interrupted inside ask: created, not yet ours
        store.close()
    run = StudyRun(sorted(_completed(study), key=lambda t: t.user_attrs["k"]), ran, interrupted,
                   time.perf_counter() - start, {"study": out / STUDY_FILE, "rows": out / "rows.jsonl"})
    run.files.update(write_results(run, target, out, seed))
    return run


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return json.dumps(value) if isinstance(value, str) else str(value)


def set_flags(target: TuningTarget, params: dict[str, Any]) -> str:
    """`params` as --set options (`simulate`, `campaign`): --set controller.<section>.<gain>=<value> …"""
    return " ".join(f"--set {key}={_toml_value(value)}" for key, value in target.overrides(params).items())


def write_results(run: StudyRun, target: TuningTarget, out: Path, seed: int) -> dict[str, Path]:
    """best.toml (when a trial completed) and summary.json."""
    files = {}
    best = run.best
    if best is not None:
        lines = [f"# best of {len(run.trials)} trials (k {best.user_attrs['k']}, objective {best.value!r}) of the study "
                 f"{out / STUDY_FILE}: campaign {target.campaign.path}, seed {seed}",
                 f"# as overrides of a run or a campaign: {set_flags(target, best.params)}",
                 f"[controller.{target.section}]"]
        lines += [f"{d.name} = {_toml_value(best.params[d.name])}" for d in target.space]
        files["best"] = out / BEST_FILE
        files["best"].write_text("\n".join(lines) + "\n", encoding="utf-8")
    cpu = [t.user_attrs.get("cpu_s", 0.0) for t in run.trials if t.user_attrs.get("ran")]
    summary = {
        "campaign": target.campaign.path, "controller": target.controller, "seed": seed,
        "trials": len(run.trials), "ran": run.ran, "interrupted": run.interrupted, "wall_s": run.wall_s,
        "cells_per_trial": len(target.cell_ids),
        "cpu_s_per_trial": math.fsum(cpu) / len(cpu) if cpu else None,
        "best": None if best is None else {"k": best.user_attrs["k"], "value": best.value, "params": best.params,
                                           "objective": best.user_attrs.get("objective"),
                                           "set": set_flags(target, best.params)},
        "files": {k: str(v) for k, v in {**run.files, **files}.items()},
    }
    files["summary"] = out / SUMMARY_FILE
    files["summary"].write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    return files
