"""`pmsm-bench paper manipulator --json`: 15 rows in continuous and sampled mode, inside the barrier."""

import json

import pytest

from hil.commands.main import main

KEYS = {"k", "xi", "r", "o", "lam", "mean_abs_eta1", "mean_abs_e1", "mean_abs_e2", "rms_eta1", "max_e_over_w"}


def sweep(capsys, *extra):
    status = main(["paper", "manipulator", "--json", *extra])
    lines = capsys.readouterr().out.strip().splitlines()
    return status, [json.loads(line) for line in lines]


def by_group(rows, group):
    return [r for r in rows if r["group"] == group]


@pytest.mark.parametrize("extra", [(), ("--sampled", "0.001")])
def test_manipulator_sweep(capsys, extra):
    status, rows = sweep(capsys, *extra)
    assert status == 0
    assert len(rows) == 15
    for row in rows:
        assert KEYS <= row.keys()
        assert 0.0 < row["max_e_over_w"] < 1.0
        assert 0.0 < row["mean_abs_eta1"] < 0.02
    assert [row["group"] for row in rows] == ["k"] * 3 + ["xi"] * 3 + ["r"] * 3 + ["o"] * 3 + ["lam"] * 3
    base = [row for row in rows if all(row[k] == 1.0 for k in ("k", "xi", "r", "o", "lam"))]
    assert len(base) == 5 and all(row["mean_abs_eta1"] == base[0]["mean_abs_eta1"] for row in base)
    # the paper's tuning notes: larger k, ξ, λ → smaller error; larger r, o → larger error
    for group, falling in (("k", True), ("xi", True), ("lam", True), ("r", False), ("o", False)):
        errors = [row["mean_abs_eta1"] for row in by_group(rows, group)]
        assert errors == sorted(errors, reverse=falling), group


def test_sampled_mode_agrees_with_continuous_time(capsys):
    _, continuous = sweep(capsys, "--duration", "5", "--jobs", "1")
    _, sampled = sweep(capsys, "--duration", "5", "--jobs", "1", "--sampled", "0.001")
    for c, s in zip(continuous, sampled):
        assert abs(c["mean_abs_eta1"] - s["mean_abs_eta1"]) < 0.2 * c["mean_abs_eta1"]
        assert abs(c["max_e_over_w"] - s["max_e_over_w"]) < 0.05


def test_bad_sample_period_is_a_config_error(capsys):
    assert main(["paper", "manipulator", "--sampled", "-1"]) == 2
    assert "--sampled" in capsys.readouterr().err
