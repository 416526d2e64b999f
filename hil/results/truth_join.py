"""The controller's per-tick trace joined with the plant's per-period true state chunk by chunk (`TruthAtTicks`): the
columns hil.results.truth.plant_truth_at_ticks makes whole, for the truth metrics of a long bus run (`up`) in
bounded memory (hil.results.truth.chunked_truth_metrics reads them chunk by chunk)."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from hil.results.chunked import column_chunks
from hil.results.truth import PLANT_SOURCES, TRUTH_COLUMNS, grid_rows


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
