"""The compiled kernels are the interpreted source: every shipped scenario, both built-in controllers,
a few hundred ticks of the offline loop compiled (this process) and interpreted (a subprocess with
NUMBA_DISABLE_JIT=1) give the same floats in every trace column (controllers/compiled.py says which
operations keep them equal)."""

import json
import math
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from controllers.compiled import JIT_DISABLED
from hil.config.scenario import load_scenario
from hil.engine.sil import run_sil

ROOT = Path(__file__).resolve().parents[3]
SCENARIOS = sorted(p.name for p in (ROOT / "scenarios").glob("*.toml"))
CONTROLLERS = ("backstepping", "cascade-pi")
TICKS = 400
#: the load step of every shipped scenario comes later: moved inside the window so both sides of it run
OVERRIDES = {"load.t_step": 0.25}

def short_scenario(name: str):
    probe = load_scenario(ROOT / "scenarios" / name)
    overrides = {"run.duration": TICKS * probe.run.ts_s}
    if "load.t_step" in _keys(name):
        overrides.update(OVERRIDES)
    return load_scenario(ROOT / "scenarios" / name, overrides)


def _keys(name: str) -> set[str]:
    data = tomllib.loads((ROOT / "scenarios" / name).read_text())
    return {f"{table}.{key}" for table, values in data.items() if isinstance(values, dict) for key in values}


def traces(name: str, controller: str) -> dict[str, list[float]]:
    result = run_sil(short_scenario(name), controller)
    return {column: [float(v) for v in values] for column, values in result.traces.items()}


def interpreted_traces() -> dict[str, dict[str, list[float]]]:
    code = ("import json, sys\n"
            "sys.path.insert(0, sys.argv[1])\n"
            "from tests.hil.engine.test_compiled_equivalence import CONTROLLERS, SCENARIOS, traces\n"
            "print(json.dumps({f'{s}/{c}': traces(s, c) for s in SCENARIOS for c in CONTROLLERS}))\n")
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-c", code, str(ROOT)], env=env, capture_output=True, text=True,
                          check=True, timeout=1200)
    return json.loads(done.stdout)


@pytest.fixture(scope="module")
def interpreted():
    return interpreted_traces()


def same(a: float, b: float) -> bool:
    return a == b or (math.isnan(a) and math.isnan(b))


@pytest.mark.skipif(JIT_DISABLED, reason="NUMBA_DISABLE_JIT is set: nothing compiled to compare")
@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("name", SCENARIOS)
def test_compiled_run_equals_interpreted(interpreted, name, controller):
    compiled = traces(name, controller)
    reference = interpreted[f"{name}/{controller}"]
    assert compiled.keys() == reference.keys()
    for column, values in reference.items():
        assert len(compiled[column]) == len(values) >= TICKS - 1, column
        differ = [k for k, (a, b) in enumerate(zip(compiled[column], values)) if not same(a, b)]
        assert not differ, f"{name} {controller} {column}: first differs at tick {differ[0]}"
