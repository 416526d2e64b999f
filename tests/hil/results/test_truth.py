"""Truth metrics on synthetic traces with known answers, and the plant-trace alignment."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from hil.results.windows import STEADY_MAX_S

from drivers.protocol import NodeState
from hil.results.truth import (TRUTH_KEYS, dominant_frequency, first_controlled_period,
                               plant_truth_at_ticks, truth_metrics)

TS = 1e-3


def _columns(n: int = 2000, **override) -> dict:
    t = np.arange(n) * TS
    cols = {"t": t, "omega_m_ref": np.full(n, 100.0), "omega_m_true": np.full(n, 100.0), "u_q": np.full(n, 50.0),
            "i_d_true": np.zeros(n), "i_q_true": np.full(n, 3.0), "tau_e": np.full(n, 5.0)}
    cols.update(override)
    return cols


def test_a_steady_run_has_no_error_ripple_or_chatter():
    m = truth_metrics(_columns(), TS, i_trip=12.0)
    assert set(m) == set(TRUTH_KEYS)
    assert m["rmse_speed_vs_ref_true"] == 0.0 and m["rmse_speed_vs_sp_true"] == 0.0 and m["speed_ripple_pp_true"] == 0.0
    assert m["torque_ripple_std"] == 0.0 and m["u_q_ac_rms"] == pytest.approx(0.0, abs=1e-12)
    assert m["peak_abs_i_true"] == 3.0 and m["peak_i_over_trip_true"] == 0.25 and m["tripped"] is False
    assert m["load_peak_dev_true"] is None and m["load_residual_true"] is None  # no load
    assert m["steady_window_s"] == pytest.approx(STEADY_MAX_S, abs=TS)


def test_a_sine_in_u_q_gives_its_frequency_amplitude_and_an_ac_rms_independent_of_the_period():
    for ts in (TS, 2 * TS, TS / 4):
        t = np.arange(round(2.0 / ts)) * ts
        u_q = 50.0 + 4.0 * np.sin(2 * math.pi * 60.0 * t)
        m = truth_metrics(_columns(t.size, t=t, u_q=u_q), ts)
        assert m["u_q_limit_cycle_hz"] == pytest.approx(60.0, abs=0.5)
        assert m["u_q_limit_cycle_amplitude"] == pytest.approx(4.0, rel=0.05)
        assert m["u_q_ac_rms"] == pytest.approx(4.0 / math.sqrt(2), rel=0.01)


def test_alternating_u_q_chatters_at_nyquist():
    u_q = 50.0 + np.where(np.arange(2000) % 2, 1.0, -1.0)
    m = truth_metrics(_columns(u_q=u_q), TS)
    assert m["u_q_ac_rms"] == pytest.approx(1.0, rel=1e-4)
    assert m["u_q_limit_cycle_hz"] == pytest.approx(500.0, abs=1.0)


def _load_step(n=2000, t_step=1.0, tau=14.0):
    t = np.arange(n) * TS
    return np.where(t >= t_step, tau, 0.0)


def test_load_response_peak_iae_recovery_and_residual_of_a_step():
    n = 2000
    t = np.arange(n) * TS
    omega = np.full(n, 100.0)
    omega[(t >= 1.0) & (t < 1.2)] = 93.0      # the dip after the load step at 1 s, back at 1.2 s
    omega[t < 0.3] = 90.0                      # start-up: not in any window but the RMSE's
    tau_e = np.where(t >= 2.0 - STEADY_MAX_S, np.where(np.arange(n) % 2, 6.0, 4.0), 50.0)
    m = truth_metrics(_columns(omega_m_true=omega, tau_e=tau_e, tau_load=_load_step()), TS, load_event_times=(1.0,))
    assert m["load_peak_dev_true"] == pytest.approx(7.0)
    assert m["load_iae_true"] == pytest.approx(7.0 * 0.2, rel=1e-6)
    assert m["load_recovery_time_true"] == pytest.approx(0.2, abs=TS)
    assert m["load_residual_true"] == 0.0
    assert m["torque_ripple_std"] == pytest.approx(1.0)
    assert m["speed_ripple_pp_true"] == 0.0
    assert m["rmse_speed_vs_ref_true"] == pytest.approx(math.sqrt((0.3 * 100 + 0.2 * 49) / 2.0))


def test_a_law_that_never_recovers_has_no_recovery_time_and_its_offset_as_residual():
    n = 2000
    t = np.arange(n) * TS
    omega = np.where(t >= 1.0, 94.0, 100.0)   # sits 6 rad/s low under the load for ever
    m = truth_metrics(_columns(omega_m_true=omega, tau_load=_load_step()), TS, load_event_times=(1.0,))
    assert m["load_recovery_time_true"] is None
    assert m["load_residual_true"] == pytest.approx(6.0)
    assert m["load_iae_true"] == pytest.approx(6.0 * 0.5, rel=1e-6)


def test_a_ramp_load_is_judged_from_its_onset_and_a_constant_one_from_the_start():
    n = 2000
    t = np.arange(n) * TS
    ramp = np.clip(10.0 * (t - 0.5), 0.0, 5.0)
    omega = 100.0 - 0.2 * ramp                  # droops 0.2 rad/s per N·m
    m = truth_metrics(_columns(omega_m_true=omega, tau_load=ramp), TS)
    assert m["load_peak_dev_true"] == pytest.approx(1.0)
    assert m["load_recovery_time_true"] == 0.0   # never left the 2-rad/s band
    constant = truth_metrics(_columns(omega_m_true=np.full(n, 99.0), tau_load=np.full(n, 3.0)), TS)
    assert constant["load_peak_dev_true"] == pytest.approx(1.0) and constant["load_residual_true"] == pytest.approx(1.0)


def test_a_periodic_load_gives_the_speed_ripple_at_its_frequency_and_no_steady_window():
    n = 3000
    t = np.arange(n) * TS
    load = 5.0 + 5.0 * np.sin(2 * math.pi * 10.0 * (t - 0.5)) * (t >= 0.5)
    omega = 100.0 + 0.8 * np.sin(2 * math.pi * 10.0 * t + 0.3) * (t >= 0.5) + 0.5 * np.sin(2 * math.pi * 37.0 * t)
    m = truth_metrics(_columns(n, omega_m_true=omega, tau_load=load), TS, load_frequency_hz=10.0)
    assert m["load_ripple_at_f_true"] == pytest.approx(0.8, rel=1e-3)
    assert m["steady_window_s"] == 0.0 and m["torque_ripple_std"] is None and m["u_q_limit_cycle_amplitude"] is None


def test_errors_against_the_set_point_and_against_the_shaped_reference_are_apart():
    n = 2000
    t = np.arange(n) * TS
    sp = np.full(n, 100.0)
    ref = np.where(t < 1.0, 100.0 * t, 100.0)  # the shaping lags the command until 1 s
    m = truth_metrics(_columns(omega_m_ref=ref, omega_m_true=ref.copy(), omega_m_sp=sp), TS)
    assert m["rmse_speed_vs_ref_true"] == 0.0
    assert m["ref_lag_max"] == pytest.approx(100.0)
    assert m["rmse_speed_vs_sp_true"] == pytest.approx(m["ref_lag_rms"])
    assert m["rmse_speed_vs_sp_true"] == pytest.approx(math.sqrt(np.mean((ref - sp) ** 2)))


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


@settings(deadline=None, max_examples=60)
@given(offset=st.floats(-10.0, 10.0), t_step=st.floats(0.3, 1.5), dip=st.floats(0.0, 20.0))
def test_a_load_step_with_a_dip_then_an_offset_has_that_residual_and_recovers_iff_within_the_band(offset, t_step, dip):
    """ω_true = 100 − dip for 0.1 s after the step, then 100 + offset: residual |offset|, peak max(dip, |offset|),
    recovery time 0.1 s (or 0 without a dip) when |offset| is inside the 2-rad/s band (2 % of 100), else null."""
    assume(abs(abs(offset) - 2.0) > 1e-6 and abs(dip - 2.0) > 1e-6)
    n = 2000
    t = np.arange(n) * TS
    omega = np.where(t >= t_step, 100.0 + offset, 100.0)
    omega[(t >= t_step) & (t < t_step + 0.1)] = 100.0 - dip
    m = truth_metrics(_columns(omega_m_true=omega, tau_load=_load_step(t_step=t_step)), TS, load_event_times=(t_step,))
    assert m["load_residual_true"] == pytest.approx(abs(offset))
    assert m["load_peak_dev_true"] == pytest.approx(max(dip, abs(offset)))
    if abs(offset) > 2.0:
        assert m["load_recovery_time_true"] is None
    elif dip > 2.0:
        assert m["load_recovery_time_true"] == pytest.approx(0.1, abs=1.5 * TS)
    else:
        assert m["load_recovery_time_true"] == 0.0
