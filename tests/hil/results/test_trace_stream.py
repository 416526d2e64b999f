"""The per-tick trace streamed to the run folder in chunks: the same columns and metrics as in memory,
read back after a run, bounded memory, and the raised duration cap."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.config.scenario import MAX_TICKS, check_duration, load_scenario
from hil.engine.sil import run_sil
from hil.errors import ConfigError
from hil.results.trace import CONTROLLER_SIGNALS, TRACE_NAME, TraceBuffer, read_trace
from hil.results.truth import scenario_truth_metrics

ROOT = Path(__file__).resolve().parents[3]
SHIPPED = sorted((ROOT / "scenarios").glob("*.toml"))
N_SIG = len(CONTROLLER_SIGNALS)


def _row(k: int) -> tuple:
    return tuple(float(k * N_SIG + i) for i in range(N_SIG))


@settings(deadline=None, max_examples=40)
@given(rows=st.lists(st.integers(0, 60), min_size=0, max_size=40, unique=True).map(sorted),
       chunk_rows=st.integers(1, 9), capacity=st.integers(1, 70))
def test_streamed_and_in_memory_traces_hold_the_same_rows_gaps_and_extras(tmp_path_factory, rows, chunk_rows, capacity):
    path = tmp_path_factory.mktemp("trace") / TRACE_NAME
    memory = TraceBuffer(capacity, ("x",), chunk_rows=chunk_rows)
    streamed = TraceBuffer(capacity, ("x",), path=path, chunk_rows=chunk_rows)
    for k in rows:
        for trace in (memory, streamed):
            assert trace.record(k, k * 1e-3, _row(k)) == (k < capacity)
            trace.record_extra(k, (-float(k),))
    expected_rows = max((k + 1 for k in rows if k < capacity), default=0)
    mid = streamed.view()  # mid-run: what is written plus the current chunk
    streamed.close()
    for view in (memory.view(), mid, streamed.view(), read_trace(path) if expected_rows else None):
        if view is None:
            continue
        assert set(view) == {"t", *CONTROLLER_SIGNALS, "x"}
        t = view["t"][:expected_rows]
        assert t.size == expected_rows
        for k in range(expected_rows):
            if k in rows:
                assert t[k] == k * 1e-3 and view[CONTROLLER_SIGNALS[3]][k] == k * N_SIG + 3 and view["x"][k] == -k
            else:
                assert math.isnan(t[k]) and math.isnan(view["omega_m"][k]) and math.isnan(view["x"][k])
    assert memory.rows == streamed.rows == expected_rows


def test_a_block_of_rows_equals_the_same_rows_one_by_one(tmp_path):
    n = 23
    t_s = np.arange(n) * 1e-3
    values = np.arange(n * N_SIG, dtype=float).reshape(n, N_SIG)
    extra = -np.arange(n, dtype=float).reshape(n, 1)
    block = TraceBuffer(20, ("x",), path=tmp_path / "block.arrows", chunk_rows=6)
    assert block.record_block(0, t_s[:9], values[:9], extra[:9]) == 9
    assert block.record_block(9, t_s[9:], values[9:], extra[9:]) == 11  # capacity 20
    single = TraceBuffer(20, ("x",), chunk_rows=7)
    for k in range(20):
        single.record(k, t_s[k], tuple(values[k]))
        single.record_extra(k, (extra[k, 0],))
    a, b = block.view(), single.view()
    assert all(np.array_equal(a[name], b[name]) for name in block.names)


def test_a_row_of_a_chunk_already_written_is_refused_with_a_reason(tmp_path):
    trace = TraceBuffer(100, path=tmp_path / TRACE_NAME, chunk_rows=4)
    trace.record(9, 9e-3, _row(9))
    with pytest.raises(ValueError, match="increasing k"):
        trace.record(2, 2e-3, _row(2))


def test_a_file_cut_short_reads_up_to_its_last_whole_chunk(tmp_path):
    path = tmp_path / TRACE_NAME
    trace = TraceBuffer(100, path=path, chunk_rows=10)
    for k in range(35):
        trace.record(k, k * 1e-3, _row(k))
    trace.close()
    data = path.read_bytes()
    path.write_bytes(data[: len(data) - 300])  # the end of the last chunk lost, as when the process was killed
    columns = read_trace(path, ("t",))
    assert np.array_equal(columns["t"], np.arange(30) * 1e-3)


def test_the_memory_of_a_streamed_trace_does_not_grow_with_its_rows(tmp_path):
    """The chunk being filled (and SPARE_CHUNKS spares) whatever the length: no block kept, the current chunk one chunk."""
    trace = TraceBuffer(200_000, path=tmp_path / TRACE_NAME, chunk_rows=512)
    for k in range(20_000):
        trace.record(k, k * 1e-3, _row(k))
    held = trace._chunk.nbytes + sum(b.nbytes for b in trace._blocks)
    assert held == 512 * (1 + N_SIG) * 8 and not trace._blocks
    trace.close()
    assert read_trace(tmp_path / TRACE_NAME, ("t",))["t"].size == 20_000


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.stem)
def test_metrics_of_a_streamed_run_are_those_of_the_in_memory_run(tmp_path, path):
    scenario = load_scenario(path)
    memory = run_sil(scenario)
    streamed = run_sil(scenario, trace_path=tmp_path / TRACE_NAME)
    assert streamed.metrics == memory.metrics  # the streamed run's from the file's chunks (hil.results.chunked)
    assert hasattr(streamed.traces, "chunks")  # … so the truth metrics are too (hil.results.truth.chunked_truth_metrics)
    assert scenario_truth_metrics(scenario, streamed.traces, False) == scenario_truth_metrics(scenario, memory.traces, False)
    on_disk = read_trace(tmp_path / TRACE_NAME)
    for name, column in memory.traces.items():
        assert np.array_equal(streamed.traces[name], column, equal_nan=True), name
        assert np.array_equal(on_disk[name][: column.size], column, equal_nan=True), name


def test_a_run_folder_is_read_back_after_a_streamed_simulate(tmp_path, capsys):
    from hil.commands.main import main

    code = main(["simulate", "scenarios/speed-step.toml", "--rerun", "off", "--no-progress", "--json",
                 "--out", str(tmp_path / "run")])
    report = json.loads(capsys.readouterr().out)
    assert code in (0, 1) and report["trace"] == TRACE_NAME  # in the run folder, beside report.json
    columns = read_trace(tmp_path / "run" / report["trace"])
    scenario = load_scenario(ROOT / "scenarios/speed-step.toml")
    assert columns["t"].size == scenario.run.n_ticks
    assert json.loads((tmp_path / "run" / "report.json").read_text())["rmse_speed"] == report["rmse_speed"]
    from hil.results.trace import scenario_metrics

    assert scenario_metrics(scenario, columns)["rmse_speed"] == report["rmse_speed"]


def test_the_duration_cap_is_24_hours_at_1_khz():
    assert check_duration(24 * 3600.0, 1e-3, "run.duration") == 86_400.0 and MAX_TICKS >= 86_400_000
    with pytest.raises(ConfigError, match="86,400,000 periods"):
        check_duration(24 * 3600.0 + 1.0, 1e-3, "run.duration")
