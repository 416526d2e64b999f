"""Static figure set (matplotlib Agg) and the Table-1 comparison."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from hil.telemetry import signals as sig
from hil.results.comparison import comparison_rows, comparison_table
from hil.telemetry.figures import figures_from_rrd, run_from_columns, write_figures
from hil.telemetry.sink import SinkSpec, open_sink
from hil.telemetry.recorder import TelemetryRecorder
from tests.support.telemetry_fakes import TS, FakeSignals, loop_row


def _columns(n=400):
    fake = FakeSignals()
    cols = {s.name: np.empty(n) for s in sig.CONTROLLER}
    for k in range(n):
        fake.update(k)
        for s in sig.CONTROLLER:
            cols[s.name][k] = getattr(fake, s.name)
    cols["t"] = np.arange(n) * TS
    cols["not_a_signal"] = np.zeros(n)
    return cols


def test_run_from_columns_keeps_known_signals_and_derives_minus_w_1():
    cols = _columns()
    run = run_from_columns(cols)
    assert "not_a_signal" not in run and "t" not in run
    np.testing.assert_array_equal(run["-w_1"][1], -cols["w_1"])
    assert run["omega_m"][0] is run["eta_1"][0]


def test_figures_only_for_panels_with_data(tmp_path):
    cols = _columns()
    cols["tau_load"] = np.full(400, np.nan)  # a panel whose only data is NaN is left out
    written = write_figures({"backstepping": run_from_columns(cols)}, tmp_path, dpi=40)
    names = {p.name for p in written}
    with_data = {"speed", "speed_error", "currents", "filter", "voltages", "adaptive", "saturation"}
    assert names == {f"{k}.png" for k in with_data} | {"overview.png"}
    for path in written:
        image = np.asarray(Image.open(path).convert("L"))
        assert image.std() > 5  # something drawn, not a blank canvas


def test_figures_from_a_recording_with_two_prefixes(tmp_path):
    sink = open_sink(SinkSpec("save", path=tmp_path / "cmp.rrd"))
    for prefix in ("backstepping", "cascade-pi"):
        fake = FakeSignals()
        with TelemetryRecorder(sink.stream, prefix=prefix) as rec:
            for k in range(200):
                fake.update(k)
                rec.record_controller(k * TS, fake.snapshot(), loop=loop_row(k))
    sink.close()
    written = figures_from_rrd(tmp_path / "cmp.rrd", tmp_path / "figs", dpi=40)
    names = {p.name for p in written}
    assert {"speed.png", "loop_timing.png", "observer.png", "overview.png"} <= names
    assert "bus_load.png" not in names and "torque.png" not in names


METRICS = {
    "backstepping": {"rmse_speed": 0.8123, "mean_abs_speed_error": 0.2, "final_abs_speed_error": 0.01,
                     "settling_time": 0.151, "overshoot": 0.5},
    "cascade-pi": {"rmse_speed": 2.5, "mean_abs_speed_error": 0.9, "final_abs_speed_error": 0.3,
                   "settling_time": None, "overshoot": 12.25},
}


def test_comparison_rows_one_per_controller():
    rows = comparison_rows(METRICS)
    assert rows[0][0] == "controller" and "convergence time [s]" in rows[0] and "overshoot [%]" in rows[0]
    assert rows[1] == ["backstepping", "0.8123", "0.2", "0.01", "0.151", "0.5"]
    assert rows[2] == ["cascade-pi", "2.5", "0.9", "0.3", "—", "12.2"]


def test_comparison_table_is_aligned():
    text = comparison_table(METRICS, title="Table 1: speed-step.toml")
    lines = text.splitlines()
    assert lines[0] == "Table 1: speed-step.toml"
    assert len({len(line) for line in lines[1:]}) == 1  # every row the same width
    assert lines[2].startswith("-")


@pytest.mark.parametrize("missing", ["overshoot", "settling_time"])
def test_comparison_missing_metric_is_a_dash(missing):
    metrics = {"x": {k: 1.0 for k in METRICS["backstepping"] if k != missing}}
    assert "—" in comparison_rows(metrics)[1]
