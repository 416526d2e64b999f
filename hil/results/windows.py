"""The windows a run is judged on: its steady window and its load-response windows.

Steady window S (ripple, chatter and limit-cycle metrics): the end of the run after the last change
of the commanded set-point ω_sp, the shaped reference ω_ref or the true load torque τ_load,

    t_c = last t_k with |ω_sp,k − ω_sp,end| > REF_TOL or |ω_ref,k − ω_ref,end| > REF_TOL
          or |τ_load,k − τ_load,end| > LOAD_TOL
    S   = [max(t_end − STEADY_MAX_S, t_c + STEADY_SETTLE_S), t_end]

and no window (None) when S is shorter than STEADY_MIN_S: a run whose reference or load moves to
its end (a sine set-point, a periodic load) has no steady window, so its ripple is not mistaken
for the signal it was asked to follow.

Load windows (load-response metrics): one per load event t_j, up to the next event or the end,

    events = the profile's event_times() (a step) if any, else the onset: the first t_k with
             |τ_load,k − τ_load,0| > LOAD_TOL (a ramp, a periodic or a speed-proportional load),
             else t_0 when the load is not zero from the start (a constant load), else none.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

#: a change of the set-point or reference larger than this ends the steady window [rad/s]
REF_TOL_RAD_S = 0.1
#: a change of the load torque larger than this ends the steady window / marks a load onset [N·m]
LOAD_TOL_NM = 0.05
#: the steady window starts this long after the last change (the transient it caused) [s]
STEADY_SETTLE_S = 0.2
#: at most the last STEADY_MAX_S of the run [s]
STEADY_MAX_S = 0.5
#: a shorter steady window is none [s]
STEADY_MIN_S = 0.2


def _last_change(t: np.ndarray, x: np.ndarray, tol: float) -> float:
    moved = np.nonzero(np.abs(x - x[-1]) > tol)[0]
    return float(t[moved[-1]]) if moved.size else float(t[0]) - STEADY_SETTLE_S


def steady_start(t_end: float, t_c: float) -> float | None:
    """The start of S for a run ending at t_end whose last change was at t_c (module docstring); None: no window.
    S holds the ticks t > start + 1e-12."""
    start = max(t_end - STEADY_MAX_S, t_c + STEADY_SETTLE_S)
    return None if t_end - start < STEADY_MIN_S - 1e-9 else start


def steady_window(t: np.ndarray, omega_sp: np.ndarray, omega_ref: np.ndarray, tau_load: np.ndarray) -> np.ndarray | None:
    """The boolean mask of the steady window S over ticks `t` (module docstring), or None."""
    t_c = max(_last_change(t, omega_sp, REF_TOL_RAD_S), _last_change(t, omega_ref, REF_TOL_RAD_S),
              _last_change(t, tau_load, LOAD_TOL_NM))
    start = steady_start(float(t[-1]), t_c)
    return None if start is None else t > start + 1e-12


def events_of(t_first: float, t_last: float, tau_load_0: float, onset_s: float | None,
              profile_events: Sequence[float]) -> tuple[float, ...]:
    """The load events of a run over [t_first, t_last] whose load starts at tau_load_0 and first moves by more than
    LOAD_TOL_NM at onset_s (None: never), `profile_events` its profile's steps (module docstring)."""
    if profile_events:
        return tuple(float(e) for e in profile_events if t_first <= e <= t_last)
    if onset_s is not None:
        return (float(onset_s),)
    return (float(t_first),) if abs(float(tau_load_0)) > LOAD_TOL_NM else ()


def load_events(t: np.ndarray, tau_load: np.ndarray, profile_events: Sequence[float]) -> tuple[float, ...]:
    """The instants t_j the load-response windows start at (module docstring)."""
    onset = np.nonzero(np.abs(tau_load - tau_load[0]) > LOAD_TOL_NM)[0]
    return events_of(t[0], t[-1], tau_load[0], t[onset[0]] if onset.size else None, profile_events)


def load_windows(t: np.ndarray, events: Sequence[float]) -> list[tuple[float, np.ndarray]]:
    """(t_j, mask of [t_j, t_j+1)) per event, the last window running to the end of the run."""
    ends = list(events[1:]) + [float(t[-1]) + 1.0]
    return [(t_j, (t >= t_j) & (t < end)) for t_j, end in zip(events, ends)]
