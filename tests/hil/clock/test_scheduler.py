"""FixedPeriodScheduler: absolute deadlines, overrun skipping, stopping, validation, thread state restored.

Exact timing behaviour is tested on a simulated clock (the scheduler's `time`
module replaced); a few tests run on the real clock with generous bounds.
"""

from __future__ import annotations

import gc
import os
import threading
import time

import pytest

import hil.clock.scheduler as scheduler_module
from hil.errors import ConfigError
from hil.clock.rt import allowed_cpus, timerfd_unavailable_reason
from hil.clock.scheduler import AUTO_STRATEGY, FixedPeriodScheduler

CALL_COST_NS = 100


class SimulatedTime:
    """Stands in for the `time` module: a clock that only moves by sleeps, work and 100 ns per reading."""

    def __init__(self) -> None:
        self.now_ns = 1_000_000_000

    def perf_counter_ns(self) -> int:
        self.now_ns += CALL_COST_NS
        return self.now_ns

    def sleep(self, seconds: float) -> None:
        self.now_ns += round(seconds * 1e9)

    def work(self, seconds: float) -> None:
        self.now_ns += round(seconds * 1e9)


@pytest.fixture
def sim_time(monkeypatch: pytest.MonkeyPatch) -> SimulatedTime:
    fake = SimulatedTime()
    monkeypatch.setattr(scheduler_module, "time", fake)
    return fake


def _recording_tick(sim: SimulatedTime, calls: list[tuple[int, float, int]], work_s=lambda k: 0.0):
    def tick(k: int, t_due_s: float) -> None:
        calls.append((k, t_due_s, sim.now_ns))
        sim.work(work_s(k))

    return tick


@pytest.mark.parametrize("strategy", ["sleep-spin", "naive"])
def test_deadlines_are_absolute_with_a_slow_tick(sim_time: SimulatedTime, strategy: str) -> None:
    period_s = 1e-3
    calls: list[tuple[int, float, int]] = []
    sched = FixedPeriodScheduler(period_s, strategy=strategy, realtime=False, freeze_gc=False)
    summary = sched.run(_recording_tick(sim_time, calls, lambda k: 0.4e-3), n_ticks=1000)

    assert [k for k, _, _ in calls] == list(range(1000))
    t0_s = calls[0][1]
    for k, t_due_s, start_ns in calls:
        assert t_due_s == pytest.approx(t0_s + k * period_s, abs=1e-9)
        assert 0 <= start_ns - t_due_s * 1e9 < 1_000  # started at its own deadline: no accumulated drift
    assert summary.ticks_run == 1000 and summary.deadline_misses == 0
    assert summary.compute_p50_s == pytest.approx(0.4e-3, abs=1e-6)


def test_overrun_skips_missed_ticks_and_resumes_on_the_grid(sim_time: SimulatedTime) -> None:
    period_s = 1e-3
    calls: list[tuple[int, float, int]] = []
    sched = FixedPeriodScheduler(period_s, realtime=False, freeze_gc=False)
    summary = sched.run(_recording_tick(sim_time, calls, lambda k: 3.5 * period_s if k == 3 else 0.0), n_ticks=12)

    ks = [k for k, _, _ in calls]
    assert ks == [0, 1, 2, 3, 7, 8, 9, 10, 11]
    t0_s = calls[0][1]
    k, t_due_s, start_ns = calls[4]
    assert t_due_s == pytest.approx(t0_s + 7 * period_s, abs=1e-9)
    assert 0 <= start_ns - t_due_s * 1e9 < 1_000
    assert summary.deadline_misses == 3 and summary.miss_events == 1 and summary.ticks_run == 9
    assert summary.overrun_fraction == pytest.approx(3 / 12)
    assert summary.lateness_max_s == pytest.approx(2.5 * period_s, abs=1e-6)


def test_a_tick_late_within_tolerance_runs_late_instead_of_being_skipped(sim_time: SimulatedTime) -> None:
    period_s = 1e-3
    calls: list[tuple[int, float, int]] = []
    sched = FixedPeriodScheduler(period_s, realtime=False, freeze_gc=False)
    summary = sched.run(_recording_tick(sim_time, calls, lambda k: 1.2 * period_s if k == 2 else 0.0), n_ticks=6)

    assert [k for k, _, _ in calls] == [0, 1, 2, 3, 4, 5]
    _, t_due_s, start_ns = calls[3]
    assert start_ns - t_due_s * 1e9 == pytest.approx(0.2e6, abs=1_000)
    assert summary.deadline_misses == 0


def test_a_tick_later_than_the_tolerance_is_skipped(sim_time: SimulatedTime) -> None:
    calls: list[tuple[int, float, int]] = []
    sched = FixedPeriodScheduler(1e-3, realtime=False, freeze_gc=False, late_tolerance_s=0.1e-3)
    summary = sched.run(_recording_tick(sim_time, calls, lambda k: 1.2e-3 if k == 2 else 0.0), n_ticks=6)

    assert [k for k, _, _ in calls] == [0, 1, 2, 4, 5]
    assert summary.deadline_misses == 1


def test_skipped_ticks_count_toward_n_ticks(sim_time: SimulatedTime) -> None:
    calls: list[tuple[int, float, int]] = []
    sched = FixedPeriodScheduler(1e-3, realtime=False, freeze_gc=False)
    summary = sched.run(_recording_tick(sim_time, calls, lambda k: 10e-3 if k == 1 else 0.0), n_ticks=5)

    assert [k for k, _, _ in calls] == [0, 1]
    assert summary.deadline_misses == 3


def test_sleep_spin_sleeps_until_the_spin_window(sim_time: SimulatedTime, monkeypatch: pytest.MonkeyPatch) -> None:
    sleeps: list[float] = []
    real_sleep = sim_time.sleep
    monkeypatch.setattr(sim_time, "sleep", lambda s: (sleeps.append(s), real_sleep(s)))
    sched = FixedPeriodScheduler(1e-3, strategy="sleep-spin", spin_s=300e-6, realtime=False, freeze_gc=False)
    sched.run(lambda k, t: None, n_ticks=3)

    assert sleeps == [pytest.approx(0.7e-3, abs=1e-6)] * 3


def _oversleeping(sim: SimulatedTime, monkeypatch: pytest.MonkeyPatch, oversleep_s) -> list[float]:
    """Every sleep lasts `oversleep_s(n)` longer than asked, like a loaded kernel; returns the sleeps asked."""
    asked: list[float] = []

    def sleep(seconds: float) -> None:
        asked.append(seconds)
        sim.now_ns += round((seconds + oversleep_s(len(asked))) * 1e9)

    monkeypatch.setattr(sim, "sleep", sleep)
    return asked


def test_adaptive_spin_settles_just_above_the_oversleep(sim_time, monkeypatch) -> None:
    _oversleeping(sim_time, monkeypatch, lambda n: 80e-6)
    sched = FixedPeriodScheduler(1e-3, realtime=False, freeze_gc=False)
    assert sched.spin_s == pytest.approx(200e-6)
    summary = sched.run(lambda k, t: None, n_ticks=4000)

    assert 85e-6 <= sched.spin_s <= 115e-6
    assert summary.deadline_misses == 0
    assert summary.lateness_max_s < 2e-6  # the spin window always covered the oversleep


def test_adaptive_spin_ignores_stalls_longer_than_half_a_period(sim_time, monkeypatch) -> None:
    _oversleeping(sim_time, monkeypatch, lambda n: 3e-3 if n % 10 == 0 else 30e-6)
    sched = FixedPeriodScheduler(1e-3, realtime=False, freeze_gc=False)
    summary = sched.run(lambda k, t: None, n_ticks=4000)

    assert sched.spin_s < 60e-6
    assert summary.deadline_misses > 0


def test_given_spin_stays_fixed(sim_time, monkeypatch) -> None:
    _oversleeping(sim_time, monkeypatch, lambda n: 80e-6)
    sched = FixedPeriodScheduler(1e-3, spin_s=50e-6, realtime=False, freeze_gc=False)
    summary = sched.run(lambda k, t: None, n_ticks=100)

    assert sched.spin_s == pytest.approx(50e-6)
    assert summary.lateness_p50_s == pytest.approx(30e-6, abs=2e-6)


def test_tick_returning_false_stops(sim_time: SimulatedTime) -> None:
    calls: list[int] = []
    sched = FixedPeriodScheduler(1e-3, realtime=False, freeze_gc=False)
    summary = sched.run(lambda k, t: (calls.append(k), k < 4)[1])
    assert calls == [0, 1, 2, 3, 4]
    assert summary.ticks_run == 5


def test_tick_exception_propagates_and_restores_gc(sim_time: SimulatedTime) -> None:
    def tick(k: int, t_due_s: float) -> None:
        assert not gc.isenabled()
        raise RuntimeError("boom")

    was_enabled = gc.isenabled()
    with pytest.raises(RuntimeError, match="boom"):
        FixedPeriodScheduler(1e-3, realtime=False).run(tick)
    assert gc.isenabled() == was_enabled


def test_real_clock_ticks_on_the_grid() -> None:
    period_s = 2e-3
    starts: list[tuple[int, float, float]] = []
    sched = FixedPeriodScheduler(period_s, realtime=False)
    summary = sched.run(lambda k, t: starts.append((k, t, time.perf_counter())), n_ticks=50)

    assert starts
    t0_s = starts[0][1] - starts[0][0] * period_s
    for k, t_due_s, start_s in starts:
        assert t_due_s == pytest.approx(t0_s + k * period_s, abs=1e-9)
        assert start_s >= t_due_s  # never early
    # how late a tick starts is a property of the host's load, measured by bench/loop_timing.py (JSON),
    # not asserted here; the T/2 rule itself is tested on the simulated clock above
    assert summary.ticks_run + summary.deadline_misses == 50
    assert summary.ticks_run == len(starts)


@pytest.mark.parametrize("use_event", [False, True])
def test_stop_from_another_thread(use_event: bool) -> None:
    sched = FixedPeriodScheduler(1e-3, realtime=False)
    stop = threading.Event()
    ticked_10 = threading.Event()
    stop_sent_at: list[float] = []

    def stopper() -> None:
        ticked_10.wait(5.0)
        time.sleep(0.02)
        stop_sent_at.append(time.perf_counter())
        (stop.set if use_event else sched.request_stop)()

    def tick(k: int, t_due_s: float) -> None:
        if k >= 10:
            ticked_10.set()

    thread = threading.Thread(target=stopper)
    thread.start()
    summary = sched.run(tick, stop=stop if use_event else None)
    returned_at = time.perf_counter()
    thread.join()

    assert summary.ticks_run + summary.deadline_misses > 20
    # within a few periods on a quiet host; 1 s leaves room for a CI host at load 10 (a stop that is
    # ignored never returns at all)
    assert 0.0 < returned_at - stop_sent_at[0] < 1.0


def test_stop_requested_before_run_returns_at_once() -> None:
    sched = FixedPeriodScheduler(1e-3, realtime=False)
    sched.request_stop()
    assert sched.run(lambda k, t: None).ticks_run == 0
    assert sched.run(lambda k, t: None, n_ticks=3).ticks_run + sched.stats.deadline_misses == 3


@pytest.mark.skipif(timerfd_unavailable_reason() is not None, reason="timerfd unavailable")
def test_timerfd_strategy_ticks_on_the_grid() -> None:
    starts: list[tuple[float, float]] = []
    sched = FixedPeriodScheduler(2e-3, strategy="timerfd", realtime=False)
    summary = sched.run(lambda k, t: starts.append((t, time.perf_counter())), n_ticks=20)
    assert summary.ticks_run + summary.deadline_misses == 20
    assert len(starts) == summary.ticks_run >= 1
    assert all(start >= due for due, start in starts)  # never early
    # due times on the fixed grid t0 + k·T (misses skip grid points, never shift the grid); the lateness of
    # each start is the host's, measured by bench/loop_timing.py
    t0_s = starts[0][0]
    assert all(abs((due - t0_s) / 2e-3 - round((due - t0_s) / 2e-3)) < 1e-6 for due, _ in starts)


def test_realtime_run_restores_the_thread_state() -> None:
    policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
    affinity = os.sched_getaffinity(0)
    gc_enabled = gc.isenabled()
    cpu = max(allowed_cpus())
    seen: list[tuple[int, set[int]]] = []
    sched = FixedPeriodScheduler(1e-3, cpu=cpu)

    def tick(k: int, t_due_s: float) -> bool:
        seen.append((os.sched_getscheduler(0), os.sched_getaffinity(0)))
        return False

    sched.run(tick)

    report = sched.rt_report
    assert report.cpu == cpu and seen[0][1] == {cpu}
    if report.fifo_priority is None:
        assert any("SCHED_FIFO" in note for note in report.notes)
    else:
        assert seen[0][0] == os.SCHED_FIFO
    assert (os.sched_getscheduler(0), os.sched_getparam(0)) == (policy, param)
    assert os.sched_getaffinity(0) == affinity
    assert gc.isenabled() == gc_enabled


def test_auto_resolves_to_the_measured_strategy_with_default_spin() -> None:
    assert FixedPeriodScheduler(1e-3).strategy == AUTO_STRATEGY
    assert FixedPeriodScheduler(1e-3, strategy="sleep-spin").spin_s == pytest.approx(200e-6)
    assert FixedPeriodScheduler(100e-6, strategy="sleep-spin").spin_s == pytest.approx(50e-6)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"period_s": 0.0}, "scheduler.period_s"),
        ({"period_s": 5.0}, "scheduler.period_s"),
        ({"period_s": 1e-3, "strategy": "busy"}, "scheduler.strategy"),
        ({"period_s": 1e-3, "strategy": "sleep-spin", "spin_s": 0.6e-3}, "scheduler.spin_s"),
        ({"period_s": 1e-3, "strategy": "naive", "spin_s": 1e-4}, "scheduler.spin_s"),
        ({"period_s": 1e-3, "late_tolerance_s": 2e-3}, "scheduler.late_tolerance_s"),
        ({"period_s": 1e-3, "late_tolerance_s": 0.0}, "scheduler.late_tolerance_s"),
        ({"period_s": 1e-3, "cpu": 4096}, "scheduler.cpu"),
        ({"period_s": 1e-3, "fifo_priority": 0}, "scheduler.fifo_priority"),
    ],
)
def test_bad_settings_name_the_key(kwargs: dict, key: str) -> None:
    with pytest.raises(ConfigError) as info:
        FixedPeriodScheduler(**kwargs)
    assert info.value.key == key
