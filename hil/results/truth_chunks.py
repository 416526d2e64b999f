"""The truth metrics of a run from its trace's chunks: hil.results.truth.truth_metrics's numbers without holding a
whole column (hil.results.chunked for the sources and the running reductions).

Three passes over the source (each reads it again), over the ticks with a finite t, ω_true and ω_ref:

    pass 1   their count n, first and last time, the load's first value τ_0 and onset (the first tick
             |τ_load − τ_0| > LOAD_TOL_NM), the last ω_sp, ω_ref, τ_load: the load events and windows W_j
    pass 2   the last change of each (the steady window's start), and per W_j its ticks' count, last time and
             last ω_sp (its recovery band)
    pass 3   Σ e², the maxima, each W_j's peak, residual and last exit from its band, and the bounded windows
             read alone: each W_j's IAE window (≤ LOAD_IAE_WINDOW_S), its ripple ticks (≤ LOAD_RIPPLE_MAX_S), the
             steady window (≤ STEADY_MAX_S) — held as arrays and judged by the same functions as in memory

The bounded windows hold what they hold because t increases along the trace (the tick time); a source whose
times do not is judged on its whole columns (the same numbers, the memory of the in-memory way).
Metrics equal truth_metrics on the whole columns to the bit (tests/hil/results/test_chunked.py).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

import numpy as np

from hil.results.chunked import LastExit, RunningMax, column_chunks, has_column, whole_columns
from hil.results.metrics import FINAL_WINDOW_S
from hil.results.pairwise import PairwiseSum
from hil.results.truth import (LOAD_BAND, LOAD_BAND_FLOOR_RAD_S, LOAD_IAE_WINDOW_S, LOAD_RESIDUAL_WINDOW_S,
                               PLANT_SOURCES, TRUTH_COLUMNS, _or_none, grid_rows, load_summary, no_truth_metrics,
                               ripple_at, ripple_start, steady_figures, truth_metrics)
from hil.results.windows import LOAD_TOL_NM, REF_TOL_RAD_S, STEADY_SETTLE_S, events_of, steady_start

_NAMES = ("t", "omega_m_true", "omega_m_ref", "i_d_true", "i_q_true", "u_q", "tau_e")


class _Pieces:
    """Arrays of a bounded window gathered piece by piece."""

    def __init__(self) -> None:
        self.parts: list[tuple[np.ndarray, ...]] = []

    def add(self, *arrays: np.ndarray) -> None:
        if arrays[0].size:
            self.parts.append(arrays)

    def arrays(self, k: int) -> list[np.ndarray]:
        return [np.concatenate([p[i] for p in self.parts]) if self.parts else np.empty(0) for i in range(k)]


def _ticks(columns, setpoint: Callable[[np.ndarray], np.ndarray] | None) -> Iterator[dict[str, np.ndarray]]:
    """Per chunk the judged ticks' t, ω_true, ω_ref, ω_sp, τ_load (NaN → 0), i_d, i_q, u_q, τ_e (as truth_metrics)."""
    load = has_column(columns, "tau_load")
    sp_column = setpoint is None and has_column(columns, "omega_m_sp")
    names = _NAMES + (("tau_load",) if load else ()) + (("omega_m_sp",) if sp_column else ())
    for chunk in column_chunks(columns, names):
        t = chunk["t"]
        ok = np.isfinite(t) & np.isfinite(chunk["omega_m_true"]) & np.isfinite(chunk["omega_m_ref"])
        # a file's columns are read-only views of its batch; the set-point kernel takes a writable array
        sp = setpoint(np.array(t)) if setpoint is not None else chunk["omega_m_sp"] if sp_column else chunk["omega_m_ref"]
        out = {name: chunk[name][ok] for name in _NAMES}
        out["omega_m_sp"] = np.asarray(sp, dtype=float)[ok]
        out["tau_load"] = np.nan_to_num(chunk["tau_load"][ok]) if load else np.zeros(out["t"].size)
        yield out


def chunked_truth_metrics(columns, ts_s: float, load_event_times: Sequence[float] = (), tripped: bool = False, *,
                          i_trip: float | None = None, load_frequency_hz: float | None = None,
                          setpoint: Callable[[np.ndarray], np.ndarray] | None = None) -> dict:
    """truth_metrics of the source `columns` (its arguments), from its chunks; `setpoint(t)`: ω_sp at the ticks t
    (scenario_truth_metrics's omega_m_sp column), else the source's omega_m_sp, else ω_ref."""
    out = no_truth_metrics(tripped)
    n, t_first, t_last, tau_0, onset, ends, increasing = 0, None, None, None, None, None, True
    for tick in _ticks(columns, setpoint):
        t = tick["t"]
        if t.size == 0:
            continue
        increasing = increasing and bool(np.all(np.diff(t) > 0)) and (t_last is None or t[0] > t_last)
        if tau_0 is None:
            t_first, tau_0 = t[0], tick["tau_load"][0]
        if onset is None:
            moved = np.nonzero(np.abs(tick["tau_load"] - tau_0) > LOAD_TOL_NM)[0]
            onset = t[moved[0]] if moved.size else None
        n, t_last = n + t.size, t[-1]
        ends = (tick["omega_m_sp"][-1], tick["omega_m_ref"][-1], tick["tau_load"][-1])
    if n < 2:
        return out
    if not increasing:
        whole = whole_columns(columns, tuple(c for c in _NAMES + ("tau_load", "omega_m_sp") if has_column(columns, c)))
        if setpoint is not None:
            whole["omega_m_sp"] = setpoint(whole["t"])
        return truth_metrics(whole, ts_s, load_event_times, tripped, i_trip=i_trip, load_frequency_hz=load_frequency_hz)
    events = events_of(t_first, t_last, tau_0, onset, load_event_times)
    bounds = list(zip(events, list(events[1:]) + [float(t_last) + 1.0]))

    # pass 2: the last changes, and each load window's count, last time and last ω_sp
    changed = [None, None, None]
    count, last_t, last_sp = [0] * len(bounds), [None] * len(bounds), [None] * len(bounds)
    for tick in _ticks(columns, setpoint):
        t = tick["t"]
        for i, (name, tol) in enumerate((("omega_m_sp", REF_TOL_RAD_S), ("omega_m_ref", REF_TOL_RAD_S),
                                         ("tau_load", LOAD_TOL_NM))):
            moved = np.nonzero(np.abs(tick[name] - ends[i]) > tol)[0]
            if moved.size:
                changed[i] = t[moved[-1]]
        for j, (t_j, end) in enumerate(bounds):
            in_w = np.nonzero((t >= t_j) & (t < end))[0]
            if in_w.size:
                count[j] += in_w.size
                last_t[j], last_sp[j] = t[in_w[-1]], tick["omega_m_sp"][in_w[-1]]
    t_c = max(float(c) if c is not None else float(t_first) - STEADY_SETTLE_S for c in changed)
    start = steady_start(float(t_last), t_c)
    windows = [j for j in range(len(bounds)) if count[j] >= 2]
    band = {j: max(LOAD_BAND_FLOOR_RAD_S, LOAD_BAND * abs(float(last_sp[j]))) for j in windows}

    # pass 3: the sums, maxima and bounded windows
    sums = {name: PairwiseSum(n) for name in ("e_sp", "e_ref", "lag")}
    final_sp, final_ref, lag_max, i_max = RunningMax(), RunningMax(), RunningMax(), RunningMax()
    peak = {j: RunningMax() for j in windows}
    residual = {j: RunningMax() for j in windows}
    exits = {j: LastExit() for j in windows}
    iae = {j: _Pieces() for j in windows}
    ripple = {j: _Pieces() for j in windows}
    steady = _Pieces()
    final_from = t_last - FINAL_WINDOW_S + 1e-12
    for tick in _ticks(columns, setpoint):
        t, omega_true, omega_ref, omega_sp = tick["t"], tick["omega_m_true"], tick["omega_m_ref"], tick["omega_m_sp"]
        e_ref, e_sp, lag = omega_true - omega_ref, omega_true - omega_sp, omega_ref - omega_sp
        sums["e_sp"].add(e_sp**2)
        sums["e_ref"].add(e_ref**2)
        sums["lag"].add(lag**2)
        final = t >= final_from
        final_sp.add(np.abs(e_sp[final]))
        final_ref.add(np.abs(e_ref[final]))
        lag_max.add(np.abs(lag))
        i_max.add(np.hypot(tick["i_d_true"], tick["i_q_true"]))
        for j in windows:
            t_j, end = bounds[j]
            in_w = (t >= t_j) & (t < end)
            t_w, err = t[in_w], np.abs(e_ref[in_w])
            peak[j].add(err)
            iae[j].add(err[t_w < t_j + LOAD_IAE_WINDOW_S])
            residual[j].add(err[t_w >= last_t[j] - LOAD_RESIDUAL_WINDOW_S + 1e-12])
            exits[j].add(t_w, err > band[j])
            if load_frequency_hz:
                usable = t_w >= ripple_start(t_j, last_t[j])
                ripple[j].add(e_ref[in_w][usable], t_w[usable])
        if start is not None:
            s = t > start + 1e-12
            steady.add(t[s], e_ref[s], tick["u_q"][s], tick["tau_e"][s])

    out["rmse_speed_vs_sp_true"] = _or_none(np.sqrt(np.float64(sums["e_sp"].value()) / n))
    out["rmse_speed_vs_ref_true"] = _or_none(np.sqrt(np.float64(sums["e_ref"].value()) / n))
    out["final_abs_speed_error_vs_sp_true"] = _or_none(final_sp.value)
    out["final_abs_speed_error_vs_ref_true"] = _or_none(final_ref.value)
    out["ref_lag_rms"] = _or_none(np.sqrt(np.float64(sums["lag"].value()) / n))
    out["ref_lag_max"] = _or_none(lag_max.value)
    peaks, iaes, residuals, recovery, never = [], [], [], [], False
    for j in windows:
        peaks.append(peak[j].value)
        iaes.append(np.sum(iae[j].arrays(1)[0]) * ts_s)
        residuals.append(residual[j].value)
        if exits[j].still_out:
            never = True
        else:
            recovery.append(float(exits[j].after - bounds[j][0]) if exits[j].outside else 0.0)
        if load_frequency_hz:
            e_w, t_w = ripple[j].arrays(2)
            ripple_at(out, e_w, t_w, t_w.size, load_frequency_hz, ts_s)
    load_summary(out, peaks, iaes, residuals, recovery, never)
    out["steady_window_s"] = 0.0
    if start is not None:
        steady_figures(out, *steady.arrays(4), ts_s)
    out["peak_abs_i_true"] = _or_none(i_max.value)
    if i_trip and out["peak_abs_i_true"] is not None:
        out["peak_i_over_trip_true"] = out["peak_abs_i_true"] / i_trip
    return out


class TruthAtTicks:
    """The controller's trace `controller` (a source: hil.results.chunked) with the plant's true state at its rows
    (TRUTH_COLUMNS; the plant trace `plant`, another source, joined as plant_truth_at_ticks joins it) chunk by chunk.

    The plant trace comes in period order (the plant writes one row per period, as it runs), so the rows of a
    controller chunk are among the plant rows read up to the first one past it; a trace that goes back is an error.
    """

    def __init__(self, controller, plant, ts_s: float, n_ticks: int, first_period: int) -> None:
        self.controller, self.plant = controller, plant
        self.ts_s, self.n_ticks, self.first_period = ts_s, n_ticks, first_period
        own = controller.names if hasattr(controller, "chunks") else tuple(controller)
        self.names = tuple(own) + tuple(c for c in TRUTH_COLUMNS if c not in own)

    def chunks(self, names: tuple[str, ...]) -> Iterator[dict[str, np.ndarray]]:
        truth = tuple(c for c in names if c in TRUTH_COLUMNS)
        own = tuple(c for c in names if c not in TRUTH_COLUMNS) or ("t",)
        sources = ("t",) + tuple(dict.fromkeys(PLANT_SOURCES[c] for c in truth))
        plant = column_chunks(self.plant, sources)
        held: list[tuple[np.ndarray, np.ndarray, dict]] = []  # (row, on grid, values) of plant rows not yet joined
        read_to = None  # the row of the last plant row read
        r0 = 0
        for chunk in column_chunks(self.controller, own):
            r1 = r0 + chunk[own[0]].size
            while read_to is None or read_to < r1:
                piece = next(plant, None)
                if piece is None:
                    break
                row, on_grid = grid_rows(np.asarray(piece["t"], dtype=float), self.ts_s, self.n_ticks,
                                         self.first_period)
                if row.size == 0:
                    continue
                if np.any(np.diff(row) < 0) or (read_to is not None and row[0] < read_to):
                    raise ValueError("the plant trace goes back in time: it cannot be joined chunk by chunk "
                                     "(plant_truth_at_ticks joins whole columns)")
                read_to = int(row[-1])
                held.append((row, on_grid, piece))
            out = {name: chunk[name] for name in names if name not in TRUTH_COLUMNS}
            for name in truth:
                column = np.full(r1 - r0, np.nan)
                for row, on_grid, piece in held:
                    mine = on_grid & (row >= r0) & (row < r1)
                    column[row[mine] - r0] = np.asarray(piece[PLANT_SOURCES[name]], dtype=float)[mine]
                out[name] = column
            held = [h for h in held if h[0][-1] >= r1]
            yield out
            r0 = r1
