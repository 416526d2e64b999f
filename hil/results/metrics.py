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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FINAL_WINDOW_S = 0.2
SETTLE_BAND = 0.02
SETTLE_FLOOR_RAD_S = 0.5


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
