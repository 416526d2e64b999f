"""A 10-s 1-kHz real-time run through the recorder, saved to .rrd and read back (issue 6, Done when #1)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from hil.telemetry import signals as sig
from hil.telemetry.recording import read_rrd
from hil.telemetry.sink import SinkSpec, open_sink
from hil.telemetry.recorder import TelemetryRecorder
from plant_emulator.params import default_pmsm
from tests.support.telemetry_fakes import TS, FakeSignals, bus_row, expected_row, loop_row, plant_row

DURATION_S = 10.0
N_TICKS = round(DURATION_S / TS)


def _realtime_run(recorder: TelemetryRecorder, n: int) -> dict:
    """Drive the recorder at 1 kHz on the wall clock (sleep to the deadline); returns the run's own metrics."""
    fake = FakeSignals()
    sum_eta2 = 0.0
    max_e1_w1 = 0.0
    peak_u = 0.0
    t0 = time.perf_counter()
    for k in range(n):
        deadline = t0 + k * TS
        delay = deadline - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        fake.update(k)
        recorder.record_controller(k * TS, fake.snapshot(), loop_row(k), bus_row(k))
        recorder.record_plant(k * TS, plant_row(k))
        sum_eta2 += fake.eta_1 * fake.eta_1
        max_e1_w1 = max(max_e1_w1, abs(fake.e_1) / fake.w_1)
        peak_u = max(peak_u, fake.u_abs)
    return {"rmse_speed": math.sqrt(sum_eta2 / n), "max_e1_over_w1": max_e1_w1, "peak_abs_u": peak_u,
            "wall_s": time.perf_counter() - t0}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("rrd") / "run.rrd"
    sink = open_sink(SinkSpec("save", path=path))
    nominal = default_pmsm()
    true = nominal.deviated(J=1.1, psi_f=0.9)
    with TelemetryRecorder(sink.stream, prefix="backstepping") as rec:
        rec.event(0.0, "state: enabled")
        rec.log_parameters("nominal", nominal, true)
        rec.log_parameters("true", true)
        metrics = _realtime_run(rec, N_TICKS)
        rec.event(DURATION_S, "fault: none", "WARN")
    sink.close()
    return read_rrd(path), rec.stats(), metrics, nominal, true


def test_lossless_at_1khz_for_10s(recorded):
    _, stats, metrics, _, _ = recorded
    assert metrics["wall_s"] >= DURATION_S - 2 * TS  # it really ran in real time
    assert stats["rows_dropped"] == 0
    assert stats["rows_shipped"] == 2 * N_TICKS  # controller rows + plant rows
    assert stats["batches_sent"] >= DURATION_S / 0.5, stats  # shipped while running (~50-ms batches), not at close


def test_every_signal_present_with_one_row_per_tick(recorded):
    rec = recorded[0]
    expected_t = np.arange(N_TICKS) * TS
    for s in sig.TIME_SERIES:
        path = sig.entity_path("backstepping", s.path)
        assert path in rec.series, f"{path} missing from the recording"
        t, values = rec.series[path]
        assert len(t) == N_TICKS, path
        np.testing.assert_allclose(t, expected_t, rtol=0, atol=1e-9)
        assert np.all(np.isfinite(values)), path


def test_values_match_the_run(recorded):
    rec = recorded[0]
    run = rec.run("backstepping")
    fake = FakeSignals()
    ks = np.arange(0, N_TICKS, 37)
    for s in sig.CONTROLLER + sig.OBSERVER + sig.DERIVED:
        got = run[s.name][1][ks]
        want = [expected_row(s.name, int(k), fake) for k in ks]
        np.testing.assert_array_equal(got, want, err_msg=s.name)
    for group, row_of in ((sig.LOOP, loop_row), (sig.BUS, bus_row), (sig.PLANT, plant_row)):
        for j, s in enumerate(group):
            np.testing.assert_array_equal(run[s.name][1][ks], [row_of(int(k))[j] for k in ks], err_msg=s.name)


def test_metrics_from_the_recording_equal_the_runs_own(recorded):
    rec, _, metrics, _, _ = recorded
    run = rec.run("backstepping")
    eta_1 = run["eta_1"][1]
    assert math.sqrt(np.mean(eta_1**2)) == pytest.approx(metrics["rmse_speed"], rel=1e-12)
    assert np.max(np.abs(run["e_1"][1]) / run["w_1"][1]) == pytest.approx(metrics["max_e1_over_w1"], rel=1e-12)
    assert np.max(run["u_abs"][1]) == metrics["peak_abs_u"]
    assert run["overruns"][1][-1] == loop_row(N_TICKS - 1)[2]


def test_events_and_static_parameters(recorded):
    rec, _, _, nominal, true = recorded
    events = rec.events[sig.entity_path("backstepping", sig.EVENTS_PATH)]
    assert events == [(0.0, "state: enabled", "INFO"), (DURATION_S, "fault: none", "WARN")]
    params = sig.entity_path("backstepping", sig.PARAMS_PATH)
    assert rec.static[f"{params}/nominal/J"] == nominal.J
    assert rec.static[f"{params}/true/J"] == pytest.approx(1.1 * nominal.J, rel=1e-12)
    assert rec.static[f"{params}/true/psi_f"] == true.psi_f
