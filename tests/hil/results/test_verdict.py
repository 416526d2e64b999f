"""The verdict of a run and the default timing criterion of real-time runs."""

from hil.results.verdict import REALTIME_DEFAULTS, effective_criteria, evaluate, verdict


def test_realtime_runs_are_judged_on_deadline_misses_unless_the_scenario_says_otherwise():
    assert effective_criteria({}, "lockstep") == {}
    assert effective_criteria({}, "realtime") == REALTIME_DEFAULTS == {"max_deadline_miss_fraction": 0.01}
    assert effective_criteria({"max_deadline_miss_fraction": 0.2}, "realtime") == {"max_deadline_miss_fraction": 0.2}
    failures = evaluate(effective_criteria({}, "realtime"), {"controller": "backstepping", "deadline_miss_fraction": 0.176})
    assert failures == ["deadline_miss_fraction = 0.176 > 0.01 (max_deadline_miss_fraction)"]


def test_verdict_order():
    assert verdict([], [], False) == "PASS"
    assert verdict(["x"], [], False) == "FAIL"
    assert verdict(["x"], ["plant trip"], False) == "FAULT"
    # issue #20: a fault is never hidden, not even by a signal that ended the run afterwards
    assert verdict(["x"], ["plant trip"], True) == "FAULT"
    assert verdict(["x"], [], True) == "INTERRUPTED"
    assert verdict(["x"], [], False, ["ran 2589 of 4000 planned ticks"]) == "INCOMPLETE"
    assert verdict([], [], False, ["ran 2589 of 4000 planned ticks"]) == "INCOMPLETE"
    assert verdict([], ["plant trip"], False, ["ran 2589 of 4000 planned ticks"]) == "FAULT"
