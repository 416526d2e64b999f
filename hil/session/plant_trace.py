"""The embedded plant's per-period true state, streamed to the run folder in chunks (memory flat).

`StreamedPlantTrace(path)` is a plant_emulator.plant.PlantHook with plant_emulator.trace.PlantTrace's
columns (TRACE_COLUMNS) and `arrays()`, written as a hil.results.trace.ChunkedTable (Arrow IPC stream at
`path`; read back with hil.results.trace.read_trace), so an endurance run's truth costs disk, not memory.
"""

from __future__ import annotations

from collections.abc import MutableMapping
from pathlib import Path

import numpy as np

from hil.results.trace import ChunkedTable
from plant_emulator.trace import TRACE_COLUMNS


class StreamedPlantTrace(ChunkedTable):
    def __init__(self, path: str | Path | None) -> None:
        super().__init__(TRACE_COLUMNS, path=path)

    def __call__(self, node, t_s: float, tau_load: float) -> None:
        m = node.model
        self.append((t_s, node.u_alpha, node.u_beta, tau_load, m.i_d, m.i_q, m.omega_m, m.theta_e, m.tau_e,
                     node.state, node.faults))

    def arrays(self) -> MutableMapping[str, np.ndarray]:
        """The columns as numpy arrays, each read from the file when asked for (the run is over: the table is
        closed first; hil.results.trace.ChunkedTable.lazy_view)."""
        self.close()
        return self.lazy_view()
