"""Columns in chunks, and the running reductions the metrics of a long run are computed with in bounded memory.

A source of columns is either a mapping of whole numpy columns or an object with `names` and `chunks(names)` (a
streamed trace's file read one record batch at a time: hil.results.trace.TraceColumns; the controller's trace
joined with the plant's truth: hil.results.truth_join.TruthAtTicks); `column_chunks` gives both as consecutive
pieces of rows, and each call reads the source again (a file: from the disk, not memory).  The metrics computed
from them: hil.results.metrics.chunked_metrics, hil.results.truth.chunked_truth_metrics.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping

import numpy as np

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
