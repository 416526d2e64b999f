"""Truth-based metrics of a run: the plant's true state judged, not the controller's (quantised) view of it.

Per-tick columns (tick k at t_k = k·Ts): the controller's ω_ref (`omega_m_ref`, the prefiltered
reference the law tracks) and u_q (`u_q`), the commanded set-point ω_sp (`omega_m_sp`, the raw
[reference] profile; ω_ref when absent), the plant's true ω_m (`omega_m_true`), i_d, i_q (`i_d_true`,
`i_q_true`), load torque τ_load (`tau_load`) and electromagnetic torque τ_e (`tau_e`).  Errors:

    e_sp  = ω_true − ω_sp    against what was commanded
    e_ref = ω_true − ω_ref   against the shaped reference the law was given
    lag   = ω_ref − ω_sp     how far the shaping is from the command (e_sp = e_ref + lag)

Windows (hil.results.windows): the whole run; the final F = the last
hil.results.metrics.FINAL_WINDOW_S (0.2 s); the steady window S; the load windows W_j from each
load event t_j.

- rmse_speed_vs_sp_true, rmse_speed_vs_ref_true        sqrt(mean(e²)), whole run           [rad/s]
- final_abs_speed_error_vs_sp_true, …_vs_ref_true      max |e| over F                      [rad/s]
- ref_lag_rms, ref_lag_max                             sqrt(mean(lag²)), max |lag|          [rad/s]
- load_peak_dev_true       max_j max |e_ref| over W_j                                       [rad/s]
- load_iae_true            max_j Σ |e_ref|·Ts over W_j ∩ [t_j, t_j + LOAD_IAE_WINDOW_S)       [rad]
- load_recovery_time_true  max_j of the time from t_j until |e_ref| stays within
                           b_j = max(LOAD_BAND_FLOOR_RAD_S, LOAD_BAND·|ω_sp(end of W_j)|) to the
                           end of W_j; null when it is outside the band at that end (never recovered) [s]
- load_residual_true       max_j max |e_ref| over the last LOAD_RESIDUAL_WINDOW_S of W_j     [rad/s]
- load_ripple_at_f_true    periodic load at f: the amplitude 2·|Σ e_ref,k·exp(−j2πf t_k)|/N of
                           e_ref at f over the whole load periods in the last LOAD_RIPPLE_MAX_S of W  [rad/s]
- steady_window_s          length of S (0 without one)                                      [s]
- speed_ripple_pp_true     max(e_ref) − min(e_ref) over S                                   [rad/s]
- torque_ripple_std        std(τ_e) over S                                                  [N·m]
- u_q_ac_rms               rms of u_q minus its least-squares line over S                   [V]
- u_q_limit_cycle_hz, u_q_limit_cycle_amplitude    dominant_frequency(u_q over S)           [Hz, V]
- torque_limit_cycle_hz, torque_limit_cycle_amplitude  dominant_frequency(τ_e over S)       [Hz, N·m]
- peak_abs_i_true          max sqrt(i_d² + i_q²), whole run                                 [A]
- peak_i_over_trip_true    peak_abs_i_true / i_trip of the true machine                     [1]
- tripped                  the plant tripped or a safety fault latched (`faults` not empty)

Every S metric is null without a steady window, every load metric without a load.  Ticks whose
truth is missing (NaN: not recorded) are left out of every window.

`truth_metrics` computes them from whole columns; `chunked_truth_metrics` the same numbers, to the bit, from a
streamed trace's chunks in bounded memory (what scenario_truth_metrics does with a trace file's columns).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence

import numpy as np

from controllers import reference
from drivers.protocol import NodeState
from hil.results.chunked import LastExit, RunningMax, column_chunks, has_column, whole_columns
from hil.results.metrics import FINAL_WINDOW_S
from hil.results.pairwise import PairwiseSum
from hil.results.windows import (LOAD_TOL_NM, REF_TOL_RAD_S, STEADY_SETTLE_S, events_of, load_events, load_windows,
                                 steady_start, steady_window)

#: IAE of a load response over at most this long after its event [s]
LOAD_IAE_WINDOW_S = 0.5
#: recovery band of a load response: this fraction of the set-point, at least the floor [1, rad/s]
LOAD_BAND = 0.02
LOAD_BAND_FLOOR_RAD_S = 0.5
#: the residual of a load response: the last part of its window [s]
LOAD_RESIDUAL_WINDOW_S = 0.2
#: the ripple of a periodic load is measured after this settling time, over at most the last LOAD_RIPPLE_MAX_S [s]
LOAD_RIPPLE_SETTLE_S = 0.2
LOAD_RIPPLE_MAX_S = 1.0
#: the plant truth columns the metrics read (hil.engine.sil.PLANT_SIGNALS order)
TRUTH_COLUMNS = ("omega_m_true", "i_d_true", "i_q_true", "tau_load", "tau_e")
#: the keys truth_metrics returns, in report order
TRUTH_KEYS = (
    "rmse_speed_vs_sp_true", "rmse_speed_vs_ref_true", "final_abs_speed_error_vs_sp_true",
    "final_abs_speed_error_vs_ref_true", "ref_lag_rms", "ref_lag_max",
    "load_peak_dev_true", "load_iae_true", "load_recovery_time_true", "load_residual_true", "load_ripple_at_f_true",
    "steady_window_s", "speed_ripple_pp_true", "torque_ripple_std", "u_q_ac_rms", "u_q_limit_cycle_hz",
    "u_q_limit_cycle_amplitude", "torque_limit_cycle_hz", "torque_limit_cycle_amplitude",
    "peak_abs_i_true", "peak_i_over_trip_true", "tripped",
)
#: metrics of earlier versions and what replaced them (docs/scenarios.md lists them)
RENAMED = {
    "rmse_speed_true": "rmse_speed_vs_ref_true",
    "final_abs_speed_error_true": "final_abs_speed_error_vs_ref_true",
    "load_dip_true": "load_peak_dev_true",
    "u_q_chatter_rms": "u_q_ac_rms",
}
#: a window shorter than this many ticks gives no ripple/chatter/spectrum (null)
_MIN_WINDOW_TICKS = 8


def _final(t_s: np.ndarray, window_s: float) -> np.ndarray:
    return t_s >= t_s[-1] - window_s + 1e-12


def _or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def dominant_frequency(x: np.ndarray, ts_s: float) -> tuple[float | None, float | None]:
    """(frequency [Hz], sine amplitude) of the largest non-DC peak of x's Hann-windowed spectrum.

    x is detrended first (its least-squares line removed), so a slow drift or the tail of a
    transient does not pose as a low-frequency oscillation.  The peak bin's neighbours refine the
    frequency by a parabola through the three magnitudes; the amplitude is that of a sine at the
    bin: 2·|X_k| / Σ w.
    """
    n = x.size
    if n < _MIN_WINDOW_TICKS or not np.all(np.isfinite(x)):
        return None, None
    window = np.hanning(n)
    spectrum = np.abs(np.fft.rfft(_detrended(x) * window))
    spectrum[0] = 0.0
    k = int(np.argmax(spectrum))
    if spectrum[k] == 0.0:
        return 0.0, 0.0
    shift = 0.0
    if 0 < k < spectrum.size - 1:
        a, b, c = spectrum[k - 1], spectrum[k], spectrum[k + 1]
        denominator = a - 2.0 * b + c
        if denominator != 0.0:
            shift = 0.5 * (a - c) / denominator
    return (k + shift) / (n * ts_s), 2.0 * float(spectrum[k]) / float(window.sum())


def _detrended(x: np.ndarray) -> np.ndarray:
    """x minus its least-squares line."""
    k_axis = np.arange(x.size, dtype=float)
    slope, offset = np.polyfit(k_axis, x, 1)
    return x - (slope * k_axis + offset)


def amplitude_at(x: np.ndarray, t: np.ndarray, frequency_hz: float) -> float:
    """The amplitude of x's component at `frequency_hz`: 2·|Σ x_k exp(−j2πf t_k)| / N (x over whole periods)."""
    return 2.0 * float(np.abs(np.sum(x * np.exp(-2j * np.pi * frequency_hz * t)))) / x.size


def no_truth_metrics(tripped: bool) -> dict:
    """Every TRUTH_KEYS key, null but `tripped`: a run whose plant truth is missing."""
    out: dict = dict.fromkeys(TRUTH_KEYS)
    out["tripped"] = bool(tripped)
    return out


def _load_response(out: dict, t: np.ndarray, e_ref: np.ndarray, omega_sp: np.ndarray, events: Sequence[float],
                   ts_s: float, load_frequency_hz: float | None) -> None:
    peak, iae, recovery, residual = [], [], [], []
    never = False
    for t_j, mask in load_windows(t, events):
        if np.count_nonzero(mask) < 2:
            continue
        t_w, err = t[mask], np.abs(e_ref[mask])
        peak.append(np.max(err))
        iae.append(np.sum(err[t_w < t_j + LOAD_IAE_WINDOW_S]) * ts_s)
        residual.append(np.max(err[_final(t_w, LOAD_RESIDUAL_WINDOW_S)]))
        band = max(LOAD_BAND_FLOOR_RAD_S, LOAD_BAND * abs(float(omega_sp[mask][-1])))
        outside = np.nonzero(err > band)[0]
        if outside.size and outside[-1] == err.size - 1:
            never = True
        else:
            recovery.append(float(t_w[outside[-1] + 1] - t_j) if outside.size else 0.0)
        if load_frequency_hz:
            usable = np.count_nonzero(t_w >= ripple_start(t_j, t_w[-1]))
            ripple_at(out, e_ref[mask], t_w, usable, load_frequency_hz, ts_s)
    load_summary(out, peak, iae, residual, recovery, never)


def ripple_start(t_j: float, t_last_s: float) -> float:
    """The ripple of a periodic load is measured over the ticks t ≥ this of its window [t_j, t_last_s]."""
    return max(t_j + LOAD_RIPPLE_SETTLE_S, t_last_s - LOAD_RIPPLE_MAX_S)


def ripple_at(out: dict, e_ref: np.ndarray, t: np.ndarray, usable: int, frequency_hz: float, ts_s: float) -> None:
    """load_ripple_at_f_true over the whole load periods among the last `usable` ticks of a window (e_ref, t: its
    ticks, or at least its last `usable` ones)."""
    n_period = round(1.0 / (frequency_hz * ts_s))
    n = (usable // n_period) * n_period if n_period >= 2 else 0
    if n:
        out["load_ripple_at_f_true"] = amplitude_at(e_ref[-n:], t[-n:], frequency_hz)


def load_summary(out: dict, peak: list, iae: list, residual: list, recovery: list, never: bool) -> None:
    """The load metrics from each window's peak, IAE, residual and recovery (`never`: one never recovered)."""
    if peak:
        out["load_peak_dev_true"] = _or_none(max(peak))
        out["load_iae_true"] = _or_none(max(iae))
        out["load_residual_true"] = _or_none(max(residual))
        out["load_recovery_time_true"] = None if never or not recovery else max(recovery)


def _steady(out: dict, t: np.ndarray, e_ref: np.ndarray, columns: Mapping[str, np.ndarray], ok: np.ndarray,
            omega_sp: np.ndarray, omega_ref: np.ndarray, tau_load: np.ndarray, ts_s: float) -> None:
    steady = steady_window(t, omega_sp, omega_ref, tau_load)
    out["steady_window_s"] = 0.0
    if steady is not None:
        steady_figures(out, t[steady], e_ref[steady], columns["u_q"][ok][steady], columns["tau_e"][ok][steady], ts_s)


def steady_figures(out: dict, t_s: np.ndarray, err_s: np.ndarray, u_q_s: np.ndarray, tau_s: np.ndarray,
                   ts_s: float) -> None:
    """The S metrics from the steady window's ticks t_s and their e_ref, u_q and τ_e (none under _MIN_WINDOW_TICKS)."""
    if t_s.size < _MIN_WINDOW_TICKS:
        return
    out["steady_window_s"] = float(t_s[-1] - t_s[0] + ts_s)
    out["speed_ripple_pp_true"] = _or_none(np.max(err_s) - np.min(err_s))
    out["torque_ripple_std"] = _or_none(np.std(tau_s))
    out["u_q_ac_rms"] = _or_none(np.sqrt(np.mean(_detrended(u_q_s) ** 2))) if np.all(np.isfinite(u_q_s)) else None
    out["u_q_limit_cycle_hz"], out["u_q_limit_cycle_amplitude"] = dominant_frequency(u_q_s, ts_s)
    out["torque_limit_cycle_hz"], out["torque_limit_cycle_amplitude"] = dominant_frequency(tau_s, ts_s)


def truth_metrics(columns: Mapping[str, np.ndarray], ts_s: float, load_event_times: Sequence[float] = (),
                  tripped: bool = False, *, i_trip: float | None = None, load_frequency_hz: float | None = None) -> dict:
    """The truth metrics (module docstring) of per-tick `columns`; every key of TRUTH_KEYS is present.

    `load_event_times`: the [load] profile's abrupt changes (a step); `i_trip`: the true machine's
    over-current trip [A]; `load_frequency_hz`: the frequency of a periodic load.
    """
    t = np.asarray(columns["t"], dtype=float)
    ok = np.isfinite(t) & np.isfinite(columns["omega_m_true"]) & np.isfinite(columns["omega_m_ref"])
    out = no_truth_metrics(tripped)
    if np.count_nonzero(ok) < 2:
        return out
    t = t[ok]
    omega_true, omega_ref = columns["omega_m_true"][ok], columns["omega_m_ref"][ok]
    omega_sp = np.asarray(columns.get("omega_m_sp", columns["omega_m_ref"]), dtype=float)[ok]
    tau_load = np.nan_to_num(np.asarray(columns.get("tau_load", np.zeros(ok.size)), dtype=float)[ok])
    e_ref, e_sp, lag = omega_true - omega_ref, omega_true - omega_sp, omega_ref - omega_sp
    final = _final(t, FINAL_WINDOW_S)
    out["rmse_speed_vs_sp_true"] = _or_none(np.sqrt(np.mean(e_sp**2)))
    out["rmse_speed_vs_ref_true"] = _or_none(np.sqrt(np.mean(e_ref**2)))
    out["final_abs_speed_error_vs_sp_true"] = _or_none(np.max(np.abs(e_sp[final])))
    out["final_abs_speed_error_vs_ref_true"] = _or_none(np.max(np.abs(e_ref[final])))
    out["ref_lag_rms"] = _or_none(np.sqrt(np.mean(lag**2)))
    out["ref_lag_max"] = _or_none(np.max(np.abs(lag)))
    events = load_events(t, tau_load, load_event_times)
    _load_response(out, t, e_ref, omega_sp, events, ts_s, load_frequency_hz)
    _steady(out, t, e_ref, columns, ok, omega_sp, omega_ref, tau_load, ts_s)
    i_abs = np.hypot(columns["i_d_true"][ok], columns["i_q_true"][ok])
    out["peak_abs_i_true"] = _or_none(np.max(i_abs))
    if i_trip and out["peak_abs_i_true"] is not None:
        out["peak_i_over_trip_true"] = out["peak_abs_i_true"] / i_trip
    return out


_CHUNK_NAMES = ("t", "omega_m_true", "omega_m_ref", "i_d_true", "i_q_true", "u_q", "tau_e")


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
    names = _CHUNK_NAMES + (("tau_load",) if load else ()) + (("omega_m_sp",) if sp_column else ())
    for chunk in column_chunks(columns, names):
        t = chunk["t"]
        ok = np.isfinite(t) & np.isfinite(chunk["omega_m_true"]) & np.isfinite(chunk["omega_m_ref"])
        # a file's columns are read-only views of its batch; the set-point kernel takes a writable array
        sp = setpoint(np.array(t)) if setpoint is not None else chunk["omega_m_sp"] if sp_column else chunk["omega_m_ref"]
        out = {name: chunk[name][ok] for name in _CHUNK_NAMES}
        out["omega_m_sp"] = np.asarray(sp, dtype=float)[ok]
        out["tau_load"] = np.nan_to_num(chunk["tau_load"][ok]) if load else np.zeros(out["t"].size)
        yield out


def chunked_truth_metrics(columns, ts_s: float, load_event_times: Sequence[float] = (), tripped: bool = False, *,
                          i_trip: float | None = None, load_frequency_hz: float | None = None,
                          setpoint: Callable[[np.ndarray], np.ndarray] | None = None) -> dict:
    """truth_metrics of the source `columns` (its arguments) from its chunks (hil.results.chunked.column_chunks), to the
    bit, holding no whole column; `setpoint(t)`: ω_sp at the ticks t (scenario_truth_metrics's omega_m_sp column),
    else the source's omega_m_sp, else ω_ref.  Three passes over the ticks with a finite t, ω_true and ω_ref:

        1  their count n, first and last time, the load's first value τ_0 and onset (the first tick
           |τ_load − τ_0| > LOAD_TOL_NM), the last ω_sp, ω_ref, τ_load: the load events and windows W_j
        2  the last change of each (the steady window's start); per W_j its ticks' count, last time and last ω_sp
        3  Σ e² in numpy's pairwise order (hil.results.pairwise), the maxima, each W_j's peak, residual and last exit
           from its band; and the bounded windows gathered alone and judged by the in-memory code: each W_j's IAE
           window (≤ LOAD_IAE_WINDOW_S) and ripple ticks (≤ LOAD_RIPPLE_MAX_S), the steady window (≤ STEADY_MAX_S)

    Those windows are bounded because t increases along a trace (the tick time); a source whose times do not is
    judged on its whole columns (the same numbers, the in-memory way's memory)."""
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
        whole = whole_columns(columns, tuple(c for c in _CHUNK_NAMES + ("tau_load", "omega_m_sp") if has_column(columns, c)))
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


def first_controlled_period(plant_trace: Mapping[str, np.ndarray], ts_s: float, mode: str) -> int | None:
    """The plant's control period k of the controller's trace row 0, from the plant's state column.

    The plant turns RUNNING on the first VOLTAGE it accepts: in lockstep that answers SENSORS k of
    the same period (row 0 = the first RUNNING period), in real time the SENSORS sent one period
    earlier (row 0 = the first RUNNING period − 1).  None when the plant never ran.
    """
    for chunk in column_chunks(plant_trace, ("t", "state")):
        running = np.nonzero(chunk["state"] == float(NodeState.RUNNING))[0]
        if running.size:
            k = int(round(float(chunk["t"][running[0]]) / ts_s))
            return k if mode == "lockstep" else max(0, k - 1)
    return None


def plant_truth_at_ticks(plant_trace: Mapping[str, np.ndarray], ts_s: float, n_ticks: int,
                         first_period: int) -> dict[str, np.ndarray]:
    """The TRUTH_COLUMNS for controller rows r < n_ticks from a plant_emulator.trace.PlantTrace.

    Row r is the plant period k = first_period + r: its trace row at t = k·Ts (the state before
    the step over [t_k, t_k+1], as the offline engine traces it); NaN where the plant has none.
    """
    row, on_grid = grid_rows(np.asarray(plant_trace["t"], dtype=float), ts_s, n_ticks, first_period)
    out = {}
    for name, source in PLANT_SOURCES.items():
        column = np.full(n_ticks, np.nan)
        column[row[on_grid]] = np.asarray(plant_trace[source], dtype=float)[on_grid]
        out[name] = column
    return out


#: the TRUTH_COLUMNS and the plant trace's (plant_emulator.trace.TRACE_COLUMNS) columns they are
PLANT_SOURCES = {"omega_m_true": "omega_m", "i_d_true": "i_d", "i_q_true": "i_q", "tau_load": "tau_load", "tau_e": "tau_e"}


def grid_rows(t: np.ndarray, ts_s: float, n_ticks: int, first_period: int) -> tuple[np.ndarray, np.ndarray]:
    """The controller row r = k − first_period of each plant trace time t (period k = rint(t/Ts)), and which of
    them are on the grid (|t − k·Ts| ≤ 1e-6·Ts) and a row 0 ≤ r < n_ticks."""
    k = np.rint(t / ts_s)
    row = (k - first_period).astype(np.int64)
    return row, (np.abs(t - k * ts_s) <= 1e-6 * ts_s) & (row >= 0) & (row < n_ticks)


def setpoint_column(scenario, t: np.ndarray) -> np.ndarray:
    """The commanded set-point ω_sp(t_k) of the scenario's [reference] profile at the ticks t [rad/s] (NaN where
    t_k is not finite): the built-in profiles' kernel in one call (controllers.reference.setpoint_column)."""
    setpoint = scenario.setpoint
    if hasattr(setpoint, "kernel_args"):
        return reference.setpoint_column(setpoint, t)
    return np.array([setpoint.value(float(t_k)) if math.isfinite(t_k) else math.nan for t_k in t])


def scenario_truth_metrics(scenario, columns: Mapping[str, np.ndarray], tripped: bool) -> dict:
    """truth_metrics with the scenario's control period, set-point, load events and frequency and trip level."""
    load = scenario.plant.load
    load_times = tuple(load.event_times()) if hasattr(load, "event_times") else ()
    if hasattr(columns, "chunks"):  # a streamed trace: from its chunks (the same numbers, bounded memory)
        return chunked_truth_metrics(columns, scenario.run.ts_s, load_times, tripped,
                                     i_trip=scenario.plant.true_pars.i_trip,
                                     load_frequency_hz=getattr(load, "frequency_hz", None),
                                     setpoint=lambda t: setpoint_column(scenario, t))
    with_sp = dict(columns)
    with_sp["omega_m_sp"] = setpoint_column(scenario, np.asarray(columns["t"], dtype=float))
    return truth_metrics(with_sp, scenario.run.ts_s, load_times, tripped, i_trip=scenario.plant.true_pars.i_trip,
                         load_frequency_hz=getattr(load, "frequency_hz", None))
