"""The one periodic worker thread of the frame writer and the telemetry shippers: it calls, it stops
for good, it never bursts after an overrun, and it refuses a period that is no period."""

import threading
import time

import pytest

from drivers.periodic import PeriodicThread


def test_it_calls_until_stopped_and_never_after():
    calls = []
    three = threading.Event()

    def work():
        calls.append(time.monotonic())
        if len(calls) >= 3:
            three.set()

    worker = PeriodicThread("test-periodic", 0.01, work)
    assert three.wait(10.0) and worker.alive()
    worker.stop()
    after = len(calls)
    time.sleep(0.05)
    assert len(calls) == after and not worker.alive()
    worker.stop()  # idempotent


def test_an_overrun_moves_the_grid_instead_of_bursting():
    """One call of 5 periods; a worker that caught up would call 4–5 times at once after it."""
    period_s = 0.02
    calls = []
    done = threading.Event()

    def work():
        calls.append(time.monotonic())
        if len(calls) == 2:
            time.sleep(5 * period_s)
        if len(calls) == 5:
            done.set()

    worker = PeriodicThread("test-overrun", period_s, work)
    try:
        assert done.wait(10.0)
    finally:
        worker.stop()
    long_end = calls[1] + 5 * period_s
    right_after = [t for t in calls[2:] if t - long_end < 0.5 * period_s]
    assert len(right_after) <= 1, [round(t - long_end, 4) for t in calls[2:]]


def test_stop_from_inside_work_does_not_wait_for_itself():
    box = {}

    def work():
        box["worker"].stop()
        box["stopped"] = True

    box["worker"] = worker = PeriodicThread("test-self-stop", 0.005, work)
    deadline = time.monotonic() + 10.0
    while worker.alive() and time.monotonic() < deadline:
        time.sleep(0.005)
    assert box.get("stopped") and not worker.alive()


@pytest.mark.parametrize("period_s", [0.0, -1.0, float("nan")])
def test_a_period_that_is_no_period_is_refused(period_s):
    with pytest.raises(ValueError, match="period_s must be > 0"):
        PeriodicThread("bad", period_s, lambda: None)
