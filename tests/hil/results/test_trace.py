"""TraceBuffer: rows by index, skipped rows NaN, capacity respected, extra columns by owner."""

import math

import numpy as np

from controllers.signals import FocSignals
from hil.results.trace import CONTROLLER_SIGNALS, TraceBuffer


def test_rows_columns_and_gaps():
    sig = FocSignals()
    trace = TraceBuffer(4, extra=("tau_load",))
    for k in (0, 2):
        sig.omega_m = 10.0 * (k + 1)
        assert trace.record(k, k * 1e-3, sig.snapshot())
        trace.columns["tau_load"][k] = 1.5
    assert not trace.record(4, 4e-3, sig.snapshot())
    view = trace.view()
    assert trace.rows == 3 and set(view) == {"t", *CONTROLLER_SIGNALS, "tau_load"}
    assert view["omega_m"][0] == 10.0 and view["omega_m"][2] == 30.0
    assert math.isnan(view["omega_m"][1]) and math.isnan(view["t"][1])
    assert np.array_equal(view["tau_load"][[0, 2]], [1.5, 1.5])


def test_telemetry_table_covers_exactly_the_controller_signals():
    from hil.telemetry import signals as sig

    assert tuple(s.name for s in sig.CONTROLLER + sig.OBSERVER) == CONTROLLER_SIGNALS
