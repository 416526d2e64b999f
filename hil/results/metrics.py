"""Control-quality metrics of a run, from its sampled traces (numpy, offline side).

The controller's view: with η_1 = ω_m,meas − ω_ref (the measured speed, as the sensor reported it,
against ω_ref, the prefiltered reference the law tracks):

- rmse_speed            = sqrt(mean(η_1²))                       [rad/s]
- mean_abs_speed_error  = mean(|η_1|)                            [rad/s]
- final_abs_speed_error = max |η_1| over the last `final_window_s` [rad/s]
- settling_time         time from the largest set-point step until ω_m stays within
                        ±band·|step| (band 2 %, at least 0.5 rad/s) of the new set-point,
                        evaluated up to the next load change                       [s]
- overshoot             100 · max(0, peak excursion past the new set-point)/|step| [%]
- rmse_speed_est        sqrt(mean((ω̂_m − ω_ref)²)) with ω̂_m the speed the law used (its estimate
                        when it runs a speed estimator, else the measurement)   [rad/s]
- max_e1_over_w1        max |e_1|/w_1 (command-filter error against its barrier; null without a filter)
- peak_abs_u            max |u_dq| applied                       [V]
- saturated_fraction    fraction of ticks with the voltage or current limit active

`compute_metrics` computes them from whole columns; `chunked_metrics` the same numbers, to the bit, from a streamed
trace's chunks in bounded memory (what hil.results.trace.scenario_metrics does with a trace file's columns).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hil.results.chunked import LastExit, RunningMax, column_chunks
from hil.results.pairwise import PairwiseSum

FINAL_WINDOW_S = 0.2
SETTLE_BAND = 0.02
SETTLE_FLOOR_RAD_S = 0.5


#: the columns of a per-tick trace the metrics read (traces_of)
METRIC_COLUMNS = ("t", "omega_m_ref", "omega_m", "omega_m_meas", "e_1", "w_1", "u_abs", "sat_voltage", "sat_current")


@dataclass(frozen=True)
class Traces:
    """Per-tick traces of a run (length N, tick k at t = k·Ts)."""

    t_s: np.ndarray
    omega_m_ref: np.ndarray
    #: the measured speed
    omega_m: np.ndarray
    e1_over_w1: np.ndarray
    u_abs: np.ndarray
    saturated: np.ndarray
    #: the speed the law used (its estimate, or the measurement)
    omega_m_est: np.ndarray | None = None


def _step_window(t_s, setpoint_events, load_event_times):
    """The largest set-point step (t, before, after) and the end of its evaluation window."""
    if not setpoint_events:
        return None, None
    t_step, before, after = max(setpoint_events, key=lambda ev: abs(ev[2] - ev[1]))
    later = [t for t in load_event_times if t > t_step]
    t_end = min(later) if later else float(t_s[-1])
    return (t_step, before, after), t_end


def settling_and_overshoot(traces: Traces, setpoint_events, load_event_times) -> tuple[float | None, float | None]:
    step, t_end = _step_window(traces.t_s, setpoint_events, load_event_times)
    if step is None or step[2] == step[1]:
        return None, None
    t_step, before, after = step
    size = after - before
    band = max(SETTLE_BAND * abs(size), SETTLE_FLOOR_RAD_S)
    window = (traces.t_s >= t_step) & (traces.t_s < t_end)
    t_w = traces.t_s[window]
    w_w = traces.omega_m[window]
    if t_w.size == 0:
        return None, None
    outside = np.nonzero(np.abs(w_w - after) > band)[0]
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == t_w.size - 1:
        settling = None
    else:
        settling = float(t_w[outside[-1] + 1] - t_step)
    excursion = (w_w - after) * math.copysign(1.0, size)
    overshoot = 100.0 * max(0.0, float(np.max(excursion))) / abs(size)
    return settling, overshoot


def compute_metrics(traces: Traces, setpoint_events=(), load_event_times=()) -> dict:
    """The metrics dict of `simulate --json` (keys documented in the module docstring)."""
    err = traces.omega_m - traces.omega_m_ref
    final = traces.t_s >= traces.t_s[-1] - FINAL_WINDOW_S + 1e-12
    e1 = traces.e1_over_w1[np.isfinite(traces.e1_over_w1)]
    settling, overshoot = settling_and_overshoot(traces, setpoint_events, load_event_times)
    est = traces.omega_m if traces.omega_m_est is None else traces.omega_m_est
    return {
        "rmse_speed": float(np.sqrt(np.mean(err**2))),
        "mean_abs_speed_error": float(np.mean(np.abs(err))),
        "final_abs_speed_error": float(np.max(np.abs(err[final]))),
        "settling_time": settling,
        "overshoot": overshoot,
        "rmse_speed_est": float(np.sqrt(np.mean((est - traces.omega_m_ref) ** 2))),
        "max_e1_over_w1": float(np.max(e1)) if e1.size else None,
        "peak_abs_u": float(np.max(traces.u_abs)),
        "saturated_fraction": float(np.mean(traces.saturated > 0.5)),
    }


def traces_row_mask(columns: dict[str, np.ndarray]) -> np.ndarray:
    """The rows traces_of keeps: finite t, measured and estimated speed."""
    return np.isfinite(columns["t"]) & np.isfinite(columns["omega_m_meas"]) & np.isfinite(columns["omega_m"])


def traces_of(columns: dict[str, np.ndarray]) -> Traces:
    """The metric inputs over the recorded rows (ticks skipped in real time hold NaN and are left out)."""
    rows = traces_row_mask(columns)
    if rows.all():
        rows = slice(None)  # every row recorded: the columns themselves, no copies
    e1 = np.abs(columns["e_1"][rows]) / columns["w_1"][rows]
    return Traces(
        t_s=columns["t"][rows],
        omega_m_ref=columns["omega_m_ref"][rows],
        omega_m=columns["omega_m_meas"][rows],
        omega_m_est=columns["omega_m"][rows],
        e1_over_w1=e1,
        u_abs=columns["u_abs"][rows],
        saturated=np.maximum(columns["sat_voltage"][rows], columns["sat_current"][rows]),
    )


def chunked_metrics(columns, setpoint_events=(), load_event_times=()) -> dict:
    """compute_metrics(traces_of(columns), setpoint_events, load_event_times) from the chunks of the source `columns`
    (hil.results.chunked.column_chunks), holding no whole column.  Two passes:

        1  the recorded rows' count n and the last one's time t_N (the final window, the step window's end)
        2  Σ η_1², Σ |η_1|, Σ (ω̂_m − ω_ref)² in numpy's pairwise order (hil.results.pairwise: the bits of np.mean
           on the whole column), the maxima (NaN-propagating, as np.max), the counts, and the largest set-point
           step's settling and overshoot (its window's last tick outside the band and the tick after it)
    """
    n, t_last = 0, None
    for chunk in column_chunks(columns, METRIC_COLUMNS):
        t = traces_of(chunk).t_s
        if t.size:
            n, t_last = n + t.size, t[-1]
    if n == 0:  # no recorded row: compute_metrics's own answer (an error)
        return compute_metrics(traces_of({name: np.empty(0) for name in METRIC_COLUMNS}))
    step, t_end = _step_window(np.array([t_last]), setpoint_events, load_event_times)
    settle = step is not None and step[2] != step[1]
    if settle:
        t_step, before, after = step
        size = after - before
        band = max(SETTLE_BAND * abs(size), SETTLE_FLOOR_RAD_S)
    squares, absolute, squares_est = PairwiseSum(n), PairwiseSum(n), PairwiseSum(n)
    final, e1_max, u_max, excursion = RunningMax(), RunningMax(), RunningMax(), RunningMax()
    e1_count = saturated = in_window = 0
    exit_ = LastExit()
    final_from = t_last - FINAL_WINDOW_S + 1e-12
    for chunk in column_chunks(columns, METRIC_COLUMNS):
        tr = traces_of(chunk)
        err = tr.omega_m - tr.omega_m_ref
        squares.add(err**2)
        absolute.add(np.abs(err))
        squares_est.add((tr.omega_m_est - tr.omega_m_ref) ** 2)
        final.add(np.abs(err[tr.t_s >= final_from]))
        e1 = tr.e1_over_w1[np.isfinite(tr.e1_over_w1)]
        e1_count += e1.size
        e1_max.add(e1)
        u_max.add(tr.u_abs)
        saturated += int(np.count_nonzero(tr.saturated > 0.5))
        if settle:
            window = (tr.t_s >= t_step) & (tr.t_s < t_end)
            t_w, w_w = tr.t_s[window], tr.omega_m[window]
            in_window += t_w.size
            exit_.add(t_w, np.abs(w_w - after) > band)
            excursion.add((w_w - after) * math.copysign(1.0, size))
    settling = overshoot = None
    if settle and in_window:
        settling = None if exit_.still_out else float(exit_.after - t_step) if exit_.outside else 0.0
        overshoot = 100.0 * max(0.0, float(excursion.value)) / abs(size)
    return {
        "rmse_speed": float(np.sqrt(np.float64(squares.value()) / n)),
        "mean_abs_speed_error": float(np.float64(absolute.value()) / n),
        "final_abs_speed_error": float(final.value),
        "settling_time": settling,
        "overshoot": overshoot,
        "rmse_speed_est": float(np.sqrt(np.float64(squares_est.value()) / n)),
        "max_e1_over_w1": float(e1_max.value) if e1_count else None,
        "peak_abs_u": float(u_max.value),
        "saturated_fraction": saturated / n,
    }
