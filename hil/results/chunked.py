"""A run's control metrics from its trace's chunks: hil.results.metrics.compute_metrics's numbers without holding a
whole column, so the end of a long run costs a few chunks of memory, not 8 bytes per tick and column.

A source of columns is either a mapping of whole numpy columns or an object with `chunks(names)` (a streamed
trace's file read one record batch at a time: hil.results.trace.TraceColumns; the controller's trace joined
with the plant's truth: hil.results.truth_chunks.TruthAtTicks); `column_chunks` gives both as consecutive pieces
of rows.  Each pass over the source reads it again (the file, not memory):

    pass 1   the recorded rows' count n and the last one's time t_N (the final window and the step window's end)
    pass 2   Σ η_1², Σ |η_1|, Σ (ω̂_m − ω_ref)² in numpy's pairwise order (hil.results.pairwise: the same bits as
             np.mean of the whole column), the maxima (NaN-propagating, as np.max), the counts, and the largest
             set-point step's settling and overshoot (the last tick outside the band and the tick after it)

Metrics equal compute_metrics(traces_of(columns)) to the bit (tests/hil/results/test_chunked.py).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping

import numpy as np

from hil.results.metrics import FINAL_WINDOW_S, SETTLE_BAND, SETTLE_FLOOR_RAD_S, _step_window, compute_metrics
from hil.results.pairwise import PairwiseSum
from hil.results.trace import METRIC_COLUMNS, traces_of

#: rows per piece of an in-memory mapping (views, no copies)
SLICE_ROWS = 65536


def column_chunks(columns, names: tuple[str, ...], slice_rows: int = SLICE_ROWS) -> Iterator[dict[str, np.ndarray]]:
    """The columns `names` of `columns` in consecutive pieces of rows: its own chunks if it has them, else slices."""
    if hasattr(columns, "chunks"):
        yield from columns.chunks(names)
        return
    arrays = {name: np.asarray(columns[name]) for name in names}
    n = min((a.size for a in arrays.values()), default=0)
    for start in range(0, n, slice_rows):
        yield {name: a[start:start + slice_rows] for name, a in arrays.items()}


class RunningMax:
    """np.max over the pieces given (NaN if any value is NaN); None before a value came."""

    def __init__(self) -> None:
        self.value = None

    def add(self, x: np.ndarray) -> None:
        if x.size:
            m = np.max(x)
            self.value = m if self.value is None else np.maximum(self.value, m)


class LastExit:
    """Over a window's ticks in order: whether one was outside its band (`outside`), and the time of the tick after
    the last one outside (`after`; `still_out`: the last tick seen is outside, so none after it)."""

    def __init__(self) -> None:
        self.outside = False
        self.still_out = False
        self.after = None

    def add(self, t_w: np.ndarray, outside: np.ndarray) -> None:
        if t_w.size == 0:
            return
        if self.still_out:
            self.after, self.still_out = t_w[0], False
        out = np.nonzero(outside)[0]
        if out.size:
            self.outside = True
            if out[-1] == t_w.size - 1:
                self.still_out, self.after = True, None
            else:
                self.after = t_w[out[-1] + 1]


def chunked_metrics(columns, setpoint_events=(), load_event_times=()) -> dict:
    """compute_metrics(traces_of(columns), setpoint_events, load_event_times), computed from `columns`' chunks."""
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


def whole_columns(columns, names: tuple[str, ...]) -> dict[str, np.ndarray]:
    """The columns `names` of a source as whole arrays (its chunks joined): for what needs them all at once."""
    parts: dict[str, list[np.ndarray]] = {name: [] for name in names}
    for chunk in column_chunks(columns, names):
        for name in names:
            parts[name].append(chunk[name])
    return {name: np.concatenate(p) if p else np.empty(0) for name, p in parts.items()}


def has_column(columns: Mapping | object, name: str) -> bool:
    """Whether a source has the column `name`."""
    return name in (columns.names if hasattr(columns, "chunks") else columns)
