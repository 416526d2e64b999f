"""Metrics from a trace's chunks (hil.results.metrics.chunked_metrics,
hil.results.truth.chunked_truth_metrics, hil.results.truth_join): the in-memory numbers to the bit,
in memory that does not grow with the trace."""

from __future__ import annotations

import math
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.protocol import NodeState
from hil.config.scenario import load_scenario
from hil.results.metrics import chunked_metrics, compute_metrics, traces_of
from hil.results.trace import CONTROLLER_SIGNALS, ChunkedTable, TraceBuffer, read_trace
from hil.results.trace import scenario_metrics
from hil.results.truth import (TRUTH_COLUMNS, chunked_truth_metrics, first_controlled_period, plant_truth_at_ticks,
                               scenario_truth_metrics, setpoint_column, truth_metrics)
from hil.results.truth_join import TruthAtTicks
from plant_emulator.trace import TRACE_COLUMNS

ROOT = Path(__file__).resolve().parents[3]
TS = 1e-3
LOADS = ("none", "step", "periodic", "ramp", "constant")


class Pieces:
    """In-memory columns given as a streamed trace gives them: `chunks(names)` in pieces cut at `cuts`."""

    def __init__(self, columns: dict[str, np.ndarray], cuts: list[int]) -> None:
        self.columns, self.names = columns, tuple(columns)
        n = columns["t"].size
        self.bounds = list(zip([0, *cuts], [*cuts, n]))

    def chunks(self, names):
        for a, b in self.bounds:
            yield {name: self.columns[name][a:b] for name in names}


def _cuts(rng, n: int, pieces: int) -> list[int]:
    return sorted(set(int(c) for c in rng.integers(1, max(n, 2), pieces))) if n > 1 else []


def _run(seed: int, n: int, load: str, gaps: float) -> tuple[dict[str, np.ndarray], tuple, tuple, float | None]:
    """A step response with a load, quantised measurement and NaN rows (ticks not recorded): columns, set-point
    events, load events, load frequency."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * TS
    t_step = float(rng.uniform(0.0, max(n * TS * 0.6, TS)))
    t_load = float(rng.uniform(t_step, n * TS)) if n > 1 else 0.0
    since = np.maximum(t - t_step, 0.0)
    sp = np.where(t >= t_step, 100.0, 0.0)
    ref = np.where(t >= t_step, 100.0 * (1.0 - np.exp(-since / 0.02)), 0.0)
    tau_load = {"none": np.zeros(n), "step": np.where(t >= t_load, 2.0, 0.0),
                "periodic": 1.0 + 0.5 * np.sin(2 * np.pi * 10.0 * t), "ramp": 0.5 * t, "constant": np.full(n, 1.5)}[load]
    true = ref + 6.0 * np.exp(-since / 0.05) * np.sin(2 * np.pi * 25.0 * since) - 0.3 * tau_load \
        + 0.05 * rng.standard_normal(n)
    meas = np.round(true * 8.0) / 8.0
    cols = {"t": t, "omega_m_ref": ref, "omega_m_sp": sp, "omega_m_true": true, "omega_m_meas": meas,
            "omega_m": meas + 0.01 * rng.standard_normal(n), "e_1": rng.standard_normal(n),
            "w_1": rng.choice([np.nan, 0.5, 2.0], n), "u_abs": 40.0 * rng.random(n), "sat_voltage": rng.random(n) < 0.1,
            "sat_current": rng.random(n) < 0.05, "u_q": 30.0 + rng.standard_normal(n), "tau_e": tau_load + rng.random(n),
            "i_d_true": rng.standard_normal(n), "i_q_true": 3.0 + rng.standard_normal(n), "tau_load": tau_load}
    cols = {name: np.asarray(c, dtype=float) for name, c in cols.items()}
    for name in ("t", "omega_m_meas", "omega_m_true", "omega_m"):
        cols[name][rng.random(n) < gaps] = np.nan
    return cols, ((t_step, 0.0, 100.0),), (t_load,) if load == "step" else (), 10.0 if load == "periodic" else None


def _same(a: dict, b: dict) -> bool:
    """Equal dicts, NaN equal to NaN (a NaN in the trace makes np.max's NaN on both sides)."""
    return a.keys() == b.keys() and all(
        x == y or (isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y))
        for x, y in ((a[k], b[k]) for k in a))


@settings(deadline=None, max_examples=120)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 4000), pieces=st.integers(0, 30), load=st.sampled_from(LOADS),
       gaps=st.sampled_from([0.0, 0.0, 0.01, 0.3]))
def test_metrics_from_chunks_are_the_whole_columns_metrics_to_the_bit(seed, n, pieces, load, gaps):
    cols, steps, load_events, frequency = _run(seed, n, load, gaps)
    cuts = _cuts(np.random.default_rng(seed + 1), n, pieces)
    source = Pieces(cols, cuts)
    rows = int(np.count_nonzero(np.isfinite(cols["t"]) & np.isfinite(cols["omega_m_meas"]) & np.isfinite(cols["omega_m"])))
    if rows:
        assert _same(chunked_metrics(source, steps, load_events), compute_metrics(traces_of(cols), steps, load_events))
    expected = truth_metrics(cols, TS, load_events, i_trip=12.0, load_frequency_hz=frequency)
    assert _same(chunked_truth_metrics(source, TS, load_events, i_trip=12.0, load_frequency_hz=frequency), expected)

    def setpoint(t):  # the set-point as a function of t, as scenario_truth_metrics gives it
        return np.where(t >= steps[0][0] + 0.05, 90.0, 0.0)

    del cols["omega_m_sp"]
    from_function = chunked_truth_metrics(Pieces(cols, cuts), TS, load_events, setpoint=setpoint)
    cols["omega_m_sp"] = setpoint(cols["t"])
    assert _same(from_function, truth_metrics(cols, TS, load_events))


def test_a_trace_whose_times_go_back_is_judged_on_its_whole_columns():
    cols, _, events, frequency = _run(5, 3000, "periodic", 0.0)
    cols["t"][[1200, 1201]] = cols["t"][[1201, 1200]]
    source = Pieces(cols, list(range(512, 3000, 512)))
    assert _same(chunked_truth_metrics(source, TS, events, load_frequency_hz=frequency),
                 truth_metrics(cols, TS, events, load_frequency_hz=frequency))


def _plant_trace(rng, periods: int) -> dict[str, np.ndarray]:
    """A plant's per-period trace in period order: some periods repeated, some missing, a few off the grid."""
    k = np.sort(rng.choice(np.arange(periods), size=periods, replace=True))
    t = k * TS + np.where(rng.random(periods) < 0.02, 0.3 * TS, 0.0)
    out = {name: rng.standard_normal(periods) for name in TRACE_COLUMNS}
    out["t"] = t
    return out


@settings(deadline=None, max_examples=60)
@given(seed=st.integers(0, 2**32 - 1), periods=st.integers(1, 3000), n_ticks=st.integers(1, 3000),
       first=st.integers(-5, 40), pieces=st.integers(0, 20), plant_pieces=st.integers(0, 20))
def test_the_plant_trace_joined_chunk_by_chunk_is_plant_truth_at_ticks(seed, periods, n_ticks, first, pieces,
                                                                       plant_pieces):
    rng = np.random.default_rng(seed)
    plant = _plant_trace(rng, periods)
    controller = Pieces({"t": np.arange(n_ticks) * TS}, _cuts(rng, n_ticks, pieces))
    joined = TruthAtTicks(controller, Pieces(plant, _cuts(rng, periods, plant_pieces)), TS, n_ticks, first)
    chunks = list(joined.chunks(("t",) + TRUTH_COLUMNS))
    whole = plant_truth_at_ticks(plant, TS, n_ticks, first)
    for name in TRUTH_COLUMNS:
        assert np.array_equal(np.concatenate([c[name] for c in chunks]), whole[name], equal_nan=True), name


def test_a_plant_trace_that_goes_back_is_refused_with_a_reason():
    plant = _plant_trace(np.random.default_rng(1), 200)
    plant["t"] = plant["t"][::-1].copy()
    joined = TruthAtTicks(Pieces({"t": np.arange(100) * TS}, [50]), Pieces(plant, [100]), TS, 100, 0)
    with pytest.raises(ValueError, match="goes back in time"):
        list(joined.chunks(("t", "omega_m_true")))


# -- a long streamed trace: bounded memory -------------------------------------------------------------------------

N_LONG = 131_072  # 128 chunks of 1 024 rows; one whole column: 1 MiB
CHUNK = 1024
BOUND_BYTES = 1 << 20  # the metrics' numpy allocations at their peak: less than one whole column


def _long_trace(tmp_path: Path) -> tuple[TraceBuffer, ChunkedTable]:
    """The controller's trace (with the offline truth columns, as simulate streams it) and a plant trace as the
    embedded plant streams it (one row per period, RUNNING from period 3 on), N_LONG rows, CHUNK-row chunks."""
    cols, _, _, _ = _run(11, N_LONG, "step", 0.001)
    trace = TraceBuffer(N_LONG, TRUTH_COLUMNS, path=tmp_path / "trace.arrows", chunk_rows=CHUNK)
    values = np.column_stack([cols.get(name, np.zeros(N_LONG)) for name in CONTROLLER_SIGNALS])
    trace.record_block(0, cols["t"], values, np.column_stack([cols[name] for name in TRUTH_COLUMNS]))
    trace.close()
    plant = ChunkedTable(TRACE_COLUMNS, path=tmp_path / "plant-trace.arrows", chunk_rows=CHUNK)
    source = {"t": np.arange(N_LONG + 3) * TS, "state": np.where(np.arange(N_LONG + 3) >= 3, float(NodeState.RUNNING), 0.0),
              "omega_m": np.r_[np.zeros(3), np.nan_to_num(cols["omega_m_true"])], "i_d": np.r_[np.zeros(3), cols["i_d_true"]],
              "i_q": np.r_[np.zeros(3), cols["i_q_true"]], "tau_load": np.r_[np.zeros(3), cols["tau_load"]],
              "tau_e": np.r_[np.zeros(3), cols["tau_e"]]}
    for k in range(N_LONG + 3):
        plant.append(tuple(float(source[name][k]) if name in source else 0.0 for name in TRACE_COLUMNS))
    plant.close()
    return trace, plant


def _peak_bytes(compute):
    tracemalloc.start()
    try:
        result = compute()
        return result, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_the_metrics_of_a_long_streamed_trace_hold_chunks_not_columns(tmp_path):
    """scenario_metrics and scenario_truth_metrics of a 128-chunk trace file: the in-memory numbers, at a peak below
    one whole column (reading whole columns, as the metrics did before, peaks at several)."""
    scenario = load_scenario(ROOT / "scenarios" / "speed-step.toml")
    trace, _ = _long_trace(tmp_path)
    path = trace.path
    streamed = trace.lazy_view()  # the closed trace of a finished run, as the engine hands it on
    setpoint_column(scenario, np.zeros(1))  # its kernel compiled first (a run's end finds it compiled: not measured)
    metrics, peak = _peak_bytes(lambda: scenario_metrics(scenario, streamed))
    truth, truth_peak = _peak_bytes(lambda: scenario_truth_metrics(scenario, streamed, False))
    whole = read_trace(path)
    assert _same(metrics, scenario_metrics(scenario, whole))
    assert _same(truth, scenario_truth_metrics(scenario, whole, False))
    assert truth["load_peak_dev_true"] is not None and truth["steady_window_s"] > 0  # the windows were judged
    assert peak < BOUND_BYTES and truth_peak < BOUND_BYTES, (peak, truth_peak)


def test_the_truth_of_a_long_bus_run_is_joined_and_judged_in_chunks(tmp_path):
    """`up`'s end: the controller's trace file joined with the plant's trace file (hil.session.bench._truth_metrics'
    way) at a peak below one whole column, with the numbers of the whole-column join."""
    scenario = load_scenario(ROOT / "scenarios" / "speed-step.toml")
    controller, plant = _long_trace(tmp_path)
    path, plant_path = controller.path, plant.path
    plant_view = plant.lazy_view()
    setpoint_column(scenario, np.zeros(1))

    def judged():
        first = first_controlled_period(plant_view, TS, "lockstep")
        joined = TruthAtTicks(controller.lazy_view(), plant_view, TS, N_LONG, first)
        return first, scenario_truth_metrics(scenario, joined, False)

    (first, truth), peak = _peak_bytes(judged)
    whole_plant = read_trace(plant_path)
    whole = {name: c for name, c in read_trace(path).items() if name not in TRUTH_COLUMNS}
    whole.update(plant_truth_at_ticks(whole_plant, TS, N_LONG, first_controlled_period(whole_plant, TS, "lockstep")))
    assert first == 3
    assert _same(truth, scenario_truth_metrics(scenario, whole, False))
    assert peak < BOUND_BYTES, peak
