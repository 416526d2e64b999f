"""The one lockstep `up` over vcan0 that several vcan tests check (`speed_step_over_vcan`).

In the micro-VM every Python start costs 30–100 s and every `up` over vcan0 starts one (its plant emulator
process): a bench run whose result three tests read — the plant process's overrides and truth, the two
recordings joined, the CAN log replayed and the run exported — is made once per session, not once per test.
Its settings serve all three: speed-step with the plant's J × 1.3 (not the scenario's 1.1) and the load step at
0.5 s (not 1.0 s), so the plant process provably got the overrides, over 1 s (the speed step, its settling and
the load step, then 0.5 s of recovery), the Rerun recording saved and the CAN log written."""

from __future__ import annotations

import contextlib
import io
import json
from dataclasses import dataclass
from pathlib import Path

import pytest

from drivers.vcan import VcanUnavailable, ensure_vcan

ROOT = Path(__file__).resolve().parents[2]
#: what the shared run changes in scenarios/speed-step.toml (simulate gets the same)
SPEED_STEP_SETS = ("--set", "machine.deviation.J=1.3", "--set", "load.t_step=0.5", "--set", "run.duration=1.0")


@dataclass(frozen=True)
class SpeedStepRun:
    """`up` of speed-step over vcan0 (lockstep, plant emulator process): its folder, exit status, report and
    stderr; `sim`: the report of `simulate` with the same overrides."""

    out: Path
    code: int
    report: dict
    err: str
    sim: dict


def _main_json(*args: str) -> tuple[int, dict, str]:
    """`pmsm-bench ARGS --json` in this process (a session fixture has no capsys): (exit status, JSON, stderr)."""
    from hil.commands.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(ROOT), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([*args, "--json"])
    lines = out.getvalue().strip().splitlines()
    return code, json.loads(lines[-1]) if lines else {}, err.getvalue()


@pytest.fixture(scope="session")
def speed_step_over_vcan(tmp_path_factory) -> SpeedStepRun:
    """One lockstep `up` of speed-step (SPEED_STEP_SETS) over vcan0 with `--rerun save --can-log`, and its
    offline simulation."""
    try:
        ensure_vcan("vcan0")
    except VcanUnavailable as exc:
        pytest.skip(str(exc))
    base = tmp_path_factory.mktemp("speed-step-over-vcan")
    out = base / "up"
    code, report, err = _main_json("up", "scenarios/speed-step.toml", "--bus", "socketcan:vcan0", "--no-progress",
                                   "--rerun", "save", "--can-log", "--out", str(out), *SPEED_STEP_SETS)
    sim_code, sim, sim_err = _main_json("simulate", "scenarios/speed-step.toml", "--rerun", "off",
                                        "--out", str(base / "sim"), *SPEED_STEP_SETS)
    assert sim_code in (0, 1), sim_err
    return SpeedStepRun(out, code, report, err, sim)
