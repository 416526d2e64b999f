"""Truth metrics on synthetic traces with known answers, and the plant-trace alignment."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drivers.protocol import NodeState
from hil.results.truth import (FINAL_WINDOW_S, TRUTH_KEYS, dominant_frequency, first_controlled_period,
                               plant_truth_at_ticks, truth_metrics)

TS = 1e-3


def _columns(n: int = 2000, **override) -> dict:
    t = np.arange(n) * TS
    cols = {"t": t, "omega_m_ref": np.full(n, 100.0), "omega_m_true": np.full(n, 100.0), "u_q": np.full(n, 50.0),
            "i_d_true": np.zeros(n), "i_q_true": np.full(n, 3.0), "tau_e": np.full(n, 5.0)}
    cols.update(override)
    return cols


def test_a_steady_run_has_no_error_ripple_or_chatter():
    m = truth_metrics(_columns(), TS)
    assert set(m) == set(TRUTH_KEYS)
    assert m["rmse_speed_true"] == 0.0 and m["speed_ripple_pp_true"] == 0.0
    assert m["torque_ripple_std"] == 0.0 and m["u_q_chatter_rms"] == 0.0
    assert m["peak_abs_i_true"] == 3.0 and m["load_dip_true"] is None and m["tripped"] is False


def test_a_sine_in_u_q_gives_its_frequency_amplitude_and_chatter():
    t = np.arange(2000) * TS
    u_q = 50.0 + 4.0 * np.sin(2 * math.pi * 60.0 * t)
    m = truth_metrics(_columns(u_q=u_q), TS)
    assert m["u_q_limit_cycle_hz"] == pytest.approx(60.0, abs=0.5)
    assert m["u_q_limit_cycle_amplitude"] == pytest.approx(4.0, rel=0.05)
    # sample-to-sample change of A·sin(ωt): RMS = A·2·sin(ωTs/2)/√2
    assert m["u_q_chatter_rms"] == pytest.approx(4.0 * 2 * math.sin(math.pi * 60.0 * TS) / math.sqrt(2), rel=0.02)


def test_alternating_u_q_chatters_at_nyquist():
    u_q = 50.0 + np.where(np.arange(2000) % 2, 1.0, -1.0)
    m = truth_metrics(_columns(u_q=u_q), TS)
    assert m["u_q_chatter_rms"] == pytest.approx(2.0)
    assert m["u_q_limit_cycle_hz"] == pytest.approx(500.0, abs=1.0)


def test_windows_are_the_final_half_second_and_the_half_second_after_a_load_event():
    n = 2000
    t = np.arange(n) * TS
    omega = np.full(n, 100.0)
    omega[(t >= 1.0) & (t < 1.2)] = 93.0      # the dip after the load step at 1 s
    omega[t < 0.3] = 90.0                      # start-up: not in any window but the RMSE's
    tau = np.where(t >= 2.0 - FINAL_WINDOW_S, np.where(np.arange(n) % 2, 6.0, 4.0), 50.0)
    m = truth_metrics(_columns(omega_m_true=omega, tau_e=tau), TS, load_event_times=(1.0,))
    assert m["load_dip_true"] == pytest.approx(7.0)
    assert m["torque_ripple_std"] == pytest.approx(1.0)
    assert m["speed_ripple_pp_true"] == 0.0
    assert m["rmse_speed_true"] == pytest.approx(math.sqrt((0.3 * 100 + 0.2 * 49) / 2.0))


def test_dominant_frequency_of_a_short_window_is_null():
    assert dominant_frequency(np.zeros(3), TS) == (None, None)


def test_plant_rows_are_aligned_to_controller_ticks():
    t = np.arange(10) * TS
    state = np.array([NodeState.INIT] * 3 + [NodeState.RUNNING] * 7, dtype=float)
    trace = {"t": t, "state": state, "omega_m": 10.0 * np.arange(10), "i_d": np.zeros(10), "i_q": np.ones(10),
             "tau_load": np.zeros(10), "tau_e": np.ones(10)}
    assert first_controlled_period(trace, TS, "lockstep") == 3
    assert first_controlled_period(trace, TS, "realtime") == 2
    cols = plant_truth_at_ticks(trace, TS, n_ticks=8, first_period=3)
    np.testing.assert_array_equal(cols["omega_m_true"][:7], 10.0 * np.arange(3, 10))
    assert math.isnan(cols["omega_m_true"][7])
