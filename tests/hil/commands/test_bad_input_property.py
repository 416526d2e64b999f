"""Property: whatever scenario document or argument a user gives, `simulate` ends with a documented exit
status, never with a traceback, and an exit 2 (bad input) leaves no run folder behind.

Documents are drawn around the shipped speed-step scenario: a key removed, a value replaced by a
value of any TOML type or an extreme number, a key misspelt, a section added, or raw bytes.
The runs are offline and shortened (`run.duration` is overridden to 0.02 s where the draw keeps it).
"""

from __future__ import annotations

import contextlib
import copy
import io
import os
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from hil.commands import status
from hil.commands.main import main

ROOT = Path(__file__).resolve().parents[3]
BASE = tomllib.loads((ROOT / "scenarios" / "speed-step.toml").read_text())
DOCUMENTED = {status.PASSED, status.FAILED, status.BAD_INPUT, status.FAULT}

values = st.one_of(
    st.none(), st.booleans(), st.integers(-10**12, 10**12), st.text(max_size=8),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0, -1, 1e-9, 1e9, 1e300, -1e300]),
    st.lists(st.floats(-1e3, 1e3), max_size=3), st.dictionaries(st.text(max_size=4), st.integers(), max_size=2),
)


def leaf_keys(doc: dict, prefix: tuple = ()) -> list[tuple]:
    out = []
    for key, value in doc.items():
        if isinstance(value, dict):
            out += leaf_keys(value, prefix + (key,))
        else:
            out.append(prefix + (key,))
    return out


KEYS = leaf_keys(BASE)


@st.composite
def documents(draw) -> dict:
    doc = copy.deepcopy(BASE)
    doc["run"]["duration"] = 0.02
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(KEYS))
        table = doc
        for part in path[:-1]:
            table = table.setdefault(part, {}) if isinstance(table, dict) else {}
        if not isinstance(table, dict):
            continue
        action = draw(st.sampled_from(["remove", "replace", "misspell", "section"]))
        if action == "remove":
            table.pop(path[-1], None)
        elif action == "replace":
            table[path[-1]] = draw(values)
        elif action == "misspell":
            if path[-1] in table:
                table[path[-1][:-1] + "x"] = table.pop(path[-1])
        else:
            doc[draw(st.text("abcdefghij_", min_size=1, max_size=6))] = {"x": 1}
    return doc


def toml_text(doc: dict) -> str:
    """A TOML rendering good enough for the values drawn (None becomes a missing key)."""
    def value(v) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, float):
            return {float("inf"): "inf", float("-inf"): "-inf"}.get(v, "nan" if v != v else repr(v))
        if isinstance(v, (int,)):
            return str(v)
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"').encode("unicode_escape").decode() + '"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f'"{k}" = {value(x)}' for k, x in v.items()) + "}"
        raise TypeError(v)

    lines: list[str] = []

    def table(name: str, body: dict) -> None:
        scalars = {k: v for k, v in body.items() if not isinstance(v, dict) and v is not None}
        lines.append(f"[{name}]")
        lines.extend(f'"{k}" = {value(v)}' for k, v in scalars.items())
        for k, v in body.items():
            if isinstance(v, dict):
                table(f'{name}."{k}"', v)

    for name, body in doc.items():
        if isinstance(body, dict):
            table(f'"{name}"', body)
    return "\n".join(lines) + "\n"


def run_simulate(tmp_path: Path, scenario: Path, *extra: str) -> tuple[int, str]:
    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = main(["simulate", str(scenario), "--rerun", "off", *extra])
    finally:
        os.chdir(cwd)
    return code, err.getvalue()


def no_run_folder(tmp_path: Path) -> bool:
    runs = tmp_path / "runs"
    return not runs.exists() or not any(runs.iterdir())


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=documents())
def test_any_scenario_document_gets_a_documented_status_and_no_traceback(tmp_path_factory, doc):
    tmp_path = tmp_path_factory.mktemp("doc")
    scenario = tmp_path / "s.toml"
    scenario.write_text(toml_text(doc))
    code, err = run_simulate(tmp_path, scenario)  # an uncaught exception fails the test here
    assert code in DOCUMENTED, err
    if code == status.BAD_INPUT:
        assert no_run_folder(tmp_path) and err.startswith("pmsm-bench simulate: error: "), err


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(raw=st.binary(max_size=64))
def test_any_bytes_as_a_scenario_are_bad_input(tmp_path_factory, raw):
    tmp_path = tmp_path_factory.mktemp("raw")
    scenario = tmp_path / "s.toml"
    scenario.write_bytes(raw)
    code, err = run_simulate(tmp_path, scenario)
    assert code == status.BAD_INPUT and no_run_folder(tmp_path), err


@pytest.mark.parametrize("extra", [["--controller", "pid"], ["--out", "/proc/x"], ["--rerun", "viewer"],
                                   ["--compare", "--out", "/proc/y"], ["--bogus"]])
def test_bad_arguments_are_bad_input_and_leave_no_folder(tmp_path, extra):
    code, err = run_simulate(tmp_path, ROOT / "scenarios" / "speed-step.toml", *extra)
    assert code == status.BAD_INPUT and no_run_folder(tmp_path) and "Traceback" not in err
