"""LoopStats math on synthetic data: percentiles, maxima, histogram, ring wrap, misses, CPU fraction."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hil.clock.loopstats import HISTOGRAM_EDGES_US, LoopStats, percentile

latenesses_ns = st.lists(st.integers(min_value=-1_000, max_value=50_000_000), min_size=1, max_size=300)


@given(latenesses_ns, st.floats(min_value=0.0, max_value=100.0))
def test_percentile_matches_numpy_linear(values: list[int], q: float) -> None:
    ordered = sorted(float(v) for v in values)
    assert percentile(ordered, q) == pytest.approx(np.percentile(ordered, q), rel=1e-12, abs=1e-9)


def test_percentile_of_nothing_is_nan() -> None:
    assert np.isnan(percentile([], 50.0))


@given(latenesses_ns)
def test_summary_figures_match_the_recorded_samples(values: list[int]) -> None:
    stats = LoopStats(capacity=len(values))
    stats.begin()
    for i, lateness_ns in enumerate(values):
        stats.record_tick(lateness_ns, 1_000 + i)
    stats.end()
    summary = stats.summary()

    assert summary.ticks_run == summary.samples == len(values)
    assert summary.lateness_max_s == pytest.approx(max(0, max(values)) * 1e-9)
    assert summary.lateness_p50_s == pytest.approx(np.percentile(values, 50) * 1e-9, abs=1e-12)
    assert summary.lateness_p99_s == pytest.approx(np.percentile(values, 99) * 1e-9, abs=1e-12)
    assert summary.compute_max_s == pytest.approx((1_000 + len(values) - 1) * 1e-9)
    assert sum(summary.lateness_histogram) == len(values)
    assert summary.deadline_misses == 0 and summary.overrun_fraction == 0.0


def test_histogram_bins_are_half_open_at_the_upper_edge() -> None:
    stats = LoopStats(capacity=16)
    for lateness_us in (0.5, 1.0, 1.999, 2.0, 10_000.0, 25_000.0):
        stats.record_tick(round(lateness_us * 1000), 0)
    histogram = stats.summary().lateness_histogram

    assert len(histogram) == len(HISTOGRAM_EDGES_US) + 1
    assert histogram[0] == 1  # < 1 µs
    assert histogram[1] == 2  # 1 .. 2 µs
    assert histogram[2] == 1  # 2 .. 5 µs
    assert histogram[-1] == 2  # ≥ 10 ms
    assert sum(histogram) == 6


def test_ring_keeps_the_last_capacity_samples_but_counts_all() -> None:
    stats = LoopStats(capacity=100)
    for i in range(1000):
        stats.record_tick(i * 1000, 500)
    summary = stats.summary()

    assert summary.ticks_run == 1000 and summary.samples == 100
    assert summary.lateness_p50_s == pytest.approx(np.percentile(np.arange(900, 1000) * 1e-6, 50))
    assert summary.lateness_max_s == pytest.approx(999e-6)
    assert sum(summary.lateness_histogram) == 1000


def test_misses_count_skipped_ticks_and_enter_lateness() -> None:
    stats = LoopStats(capacity=64)
    for _ in range(47):
        stats.record_tick(2_000, 10_000)
    stats.record_miss(2_600_000, 3)
    snapshot = stats.snapshot()

    assert (snapshot.ticks_run, snapshot.deadline_misses, snapshot.miss_events) == (47, 3, 1)
    assert snapshot.overrun_fraction == pytest.approx(3 / 50)
    assert snapshot.lateness_max_s == pytest.approx(2.6e-3)
    assert snapshot.compute_max_s == pytest.approx(10e-6)
    assert stats.summary().samples == 48


def test_reset_forgets_everything() -> None:
    stats = LoopStats(capacity=8)
    stats.record_tick(5_000, 5_000)
    stats.record_miss(9_000_000, 2)
    stats.reset()
    summary = stats.summary()
    assert (summary.ticks_run, summary.deadline_misses, summary.samples, summary.lateness_max_s) == (0, 0, 0, 0.0)
    assert sum(summary.lateness_histogram) == 0


def test_to_dict_reports_microseconds() -> None:
    stats = LoopStats(capacity=8)
    stats.record_tick(3_000, 7_000)
    stats.record_miss(4_000_000, 1)
    result = stats.summary().to_dict()

    assert result["lateness_max_us"] == pytest.approx(4000.0)
    assert result["compute_p50_us"] == pytest.approx(7.0)
    assert result["overrun_fraction"] == pytest.approx(0.5)
    assert result["lateness_histogram_edges_us"] == list(HISTOGRAM_EDGES_US)
    assert "lateness_max_s" not in result


def _cpu_fraction_of(activity) -> float:
    stats = LoopStats(capacity=8)
    stats.begin()
    activity()
    stats.end()
    return stats.snapshot().cpu_fraction


def test_cpu_fraction_tells_spinning_from_sleeping() -> None:
    def spin() -> None:
        t_end = time.perf_counter() + 0.05
        while time.perf_counter() < t_end:
            pass

    assert _cpu_fraction_of(lambda: time.sleep(0.05)) < 0.05
    assert _cpu_fraction_of(spin) > 0.1  # well below 1: other processes share the cores


def test_snapshot_is_live_from_another_thread() -> None:
    stats = LoopStats(capacity=256)
    started = threading.Event()
    release = threading.Event()

    def loop() -> None:
        stats.begin()
        for i in range(500):
            stats.record_tick(i, i)
        stats.record_miss(7_000_000, 4)
        started.set()
        release.wait(5.0)
        stats.end()

    worker = threading.Thread(target=loop)
    worker.start()
    assert started.wait(5.0)
    live = stats.snapshot()
    release.set()
    worker.join()

    assert (live.ticks_run, live.deadline_misses) == (500, 4)
    assert live.lateness_max_s == pytest.approx(7e-3)
    assert live.elapsed_s > 0.0 and 0.0 <= live.cpu_fraction <= 1.0
