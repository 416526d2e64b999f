"""Truth-based metrics of a run: the plant's true state judged, not the controller's (quantised) view of it.

Per-tick columns (tick k at t_k = k·Ts): the controller's ω_ref (`omega_m_ref`) and u_q (`u_q`),
the plant's true ω_m (`omega_m_true`), i_d, i_q (`i_d_true`, `i_q_true`) and electromagnetic
torque τ_e (`tau_e`).  With e = ω_true − ω_ref and the final window F = the last FINAL_WINDOW_S
of the run:

- rmse_speed_true              sqrt(mean(e²)) over the whole run                      [rad/s]
- final_abs_speed_error_true   max |e| over the last hil.results.metrics.FINAL_WINDOW_S (0.2 s) [rad/s]
- load_dip_true                max over the load events t_j of max |e| on [t_j, t_j + LOAD_WINDOW_S)
                               (null without load events)                             [rad/s]
- speed_ripple_pp_true         max(e) − min(e) over F                                 [rad/s]
- torque_ripple_std            std(τ_e) over F                                        [N·m]
- u_q_chatter_rms              sqrt(mean((u_q,k − u_q,k−1)²)) over F                  [V]
- u_q_limit_cycle_hz           frequency of the largest peak of the Hann-windowed amplitude
                               spectrum of u_q minus its least-squares line over F (DC
                               excluded, parabolic interpolation between bins)        [Hz]
- u_q_limit_cycle_amplitude    that peak as the amplitude of a sine: 2·|U(f)| / Σw     [V]
- peak_abs_i_true              max sqrt(i_d² + i_q²) over the whole run               [A]
- tripped                      the plant tripped or a safety fault latched (`faults` not empty)

Ticks whose truth is missing (NaN: not recorded) are left out of every window.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from drivers.protocol import NodeState
from hil.results.metrics import FINAL_WINDOW_S as SPEED_FINAL_WINDOW_S

#: the final window of the ripple, chatter and limit-cycle metrics [s]
FINAL_WINDOW_S = 0.5
#: how long after a load event its speed dip is looked for [s]
LOAD_WINDOW_S = 0.5
#: the plant truth columns the metrics read (hil.engine.sil.PLANT_SIGNALS order)
TRUTH_COLUMNS = ("omega_m_true", "i_d_true", "i_q_true", "tau_load", "tau_e")
#: the keys truth_metrics returns, in report order
TRUTH_KEYS = (
    "rmse_speed_true", "final_abs_speed_error_true", "load_dip_true", "speed_ripple_pp_true",
    "torque_ripple_std", "u_q_chatter_rms", "u_q_limit_cycle_hz", "u_q_limit_cycle_amplitude",
    "peak_abs_i_true", "tripped",
)
#: a final window shorter than this many ticks gives no ripple/chatter/spectrum (null)
_MIN_WINDOW_TICKS = 8


def _final(t_s: np.ndarray, window_s: float) -> np.ndarray:
    return t_s >= t_s[-1] - window_s + 1e-12


def _or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def dominant_frequency(x: np.ndarray, ts_s: float) -> tuple[float | None, float | None]:
    """(frequency [Hz], sine amplitude) of the largest non-DC peak of x's Hann-windowed spectrum.

    x is detrended first (its least-squares line removed), so a slow drift or the tail of a
    transient does not pose as a low-frequency oscillation.  The peak bin's neighbours refine the frequency by a parabola through the three magnitudes;
    the amplitude is that of a sine at the bin: 2·|X_k| / Σ w.
    """
    n = x.size
    if n < _MIN_WINDOW_TICKS or not np.all(np.isfinite(x)):
        return None, None
    window = np.hanning(n)
    k_axis = np.arange(n, dtype=float)
    slope, offset = np.polyfit(k_axis, x, 1)
    spectrum = np.abs(np.fft.rfft((x - (slope * k_axis + offset)) * window))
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


def no_truth_metrics(tripped: bool) -> dict:
    """Every TRUTH_KEYS key, null but `tripped`: a run whose plant truth is missing."""
    out: dict = dict.fromkeys(TRUTH_KEYS)
    out["tripped"] = bool(tripped)
    return out


def truth_metrics(columns: Mapping[str, np.ndarray], ts_s: float, load_event_times: Sequence[float] = (),
                  tripped: bool = False) -> dict:
    """The truth metrics (module docstring) of per-tick `columns`; every key of TRUTH_KEYS is present."""
    t = np.asarray(columns["t"], dtype=float)
    ok = np.isfinite(t) & np.isfinite(columns["omega_m_true"]) & np.isfinite(columns["omega_m_ref"])
    out = no_truth_metrics(tripped)
    if np.count_nonzero(ok) < 2:
        return out
    t = t[ok]
    err = columns["omega_m_true"][ok] - columns["omega_m_ref"][ok]
    i_abs = np.hypot(columns["i_d_true"][ok], columns["i_q_true"][ok])
    tau_e = columns["tau_e"][ok]
    u_q = columns["u_q"][ok]
    final = _final(t, FINAL_WINDOW_S)
    out["rmse_speed_true"] = _or_none(np.sqrt(np.mean(err**2)))
    out["final_abs_speed_error_true"] = _or_none(np.max(np.abs(err[_final(t, SPEED_FINAL_WINDOW_S)])))
    dips = [np.max(np.abs(err[(t >= t_j) & (t < t_j + LOAD_WINDOW_S)]))
            for t_j in load_event_times if np.any((t >= t_j) & (t < t_j + LOAD_WINDOW_S))]
    out["load_dip_true"] = _or_none(max(dips)) if dips else None
    out["peak_abs_i_true"] = _or_none(np.max(i_abs))
    if np.count_nonzero(final) >= _MIN_WINDOW_TICKS:
        err_f, u_q_f = err[final], u_q[final]
        out["speed_ripple_pp_true"] = _or_none(np.max(err_f) - np.min(err_f))
        out["torque_ripple_std"] = _or_none(np.std(tau_e[final]))
        out["u_q_chatter_rms"] = _or_none(np.sqrt(np.mean(np.diff(u_q_f) ** 2)))
        hz, amplitude = dominant_frequency(u_q_f, ts_s)
        out["u_q_limit_cycle_hz"] = hz
        out["u_q_limit_cycle_amplitude"] = amplitude
    return out


def first_controlled_period(plant_trace: Mapping[str, np.ndarray], ts_s: float, mode: str) -> int | None:
    """The plant's control period k of the controller's trace row 0, from the plant's state column.

    The plant turns RUNNING on the first VOLTAGE it accepts: in lockstep that answers SENSORS k of
    the same period (row 0 = the first RUNNING period), in real time the SENSORS sent one period
    earlier (row 0 = the first RUNNING period − 1).  None when the plant never ran.
    """
    running = np.nonzero(plant_trace["state"] == float(NodeState.RUNNING))[0]
    if running.size == 0:
        return None
    k = int(round(float(plant_trace["t"][running[0]]) / ts_s))
    return k if mode == "lockstep" else max(0, k - 1)


def plant_truth_at_ticks(plant_trace: Mapping[str, np.ndarray], ts_s: float, n_ticks: int,
                         first_period: int) -> dict[str, np.ndarray]:
    """The TRUTH_COLUMNS for controller rows r < n_ticks from a plant_emulator.trace.PlantTrace.

    Row r is the plant period k = first_period + r: its trace row at t = k·Ts (the state before
    the step over [t_k, t_k+1], as the offline engine traces it); NaN where the plant has none.
    """
    names = {"omega_m_true": "omega_m", "i_d_true": "i_d", "i_q_true": "i_q", "tau_load": "tau_load", "tau_e": "tau_e"}
    t = np.asarray(plant_trace["t"], dtype=float)
    k = np.rint(t / ts_s)
    row = (k - first_period).astype(np.int64)
    on_grid = (np.abs(t - k * ts_s) <= 1e-6 * ts_s) & (row >= 0) & (row < n_ticks)
    out = {}
    for name, source in names.items():
        column = np.full(n_ticks, np.nan)
        column[row[on_grid]] = np.asarray(plant_trace[source], dtype=float)[on_grid]
        out[name] = column
    return out


def scenario_truth_metrics(scenario, columns: Mapping[str, np.ndarray], tripped: bool) -> dict:
    """truth_metrics with the scenario's control period and its [load] profile's events."""
    load = scenario.plant.load
    load_times = tuple(load.event_times()) if hasattr(load, "event_times") else ()
    return truth_metrics(columns, scenario.run.ts_s, load_times, tripped)
