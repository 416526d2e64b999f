"""A run is complete or it is not a pass (issue #20): each shortfall is named, and the verdict is INCOMPLETE."""

from hil.results.completeness import incomplete_reasons
from hil.results.verdict import VERDICTS, verdict

COMPLETE = {"ticks": 4000, "ticks_planned": 4000, "ticks_answered": 4000,
            "telemetry": {"run": {"rows_recorded": 8000, "rows_shipped": 8000, "rows_dropped": 0}},
            "can_log": {"path": "bus.blf", "frames_dropped": 0, "write_error": ""}}


def test_a_complete_run_has_no_reason():
    assert incomplete_reasons(COMPLETE) == []
    assert incomplete_reasons({"ticks": 10}) == []  # a report without the counts (offline) is not judged here


def test_a_run_that_ended_early_on_a_forged_stopped_is_incomplete():
    reasons = incomplete_reasons({**COMPLETE, "ticks": 2589, "ticks_answered": 2589})
    assert reasons == ["ran 2589 of 4000 planned ticks"]
    assert verdict([], [], False, reasons) == "INCOMPLETE"


def test_ticks_the_clock_counted_but_never_answered_are_named():
    # issue #20: copies moved the controller's clock, "3000/3000 ticks" with 2 550 answered
    reasons = incomplete_reasons({**COMPLETE, "ticks_answered": 2550})
    assert reasons == ["answered 2550 of the 4000 ticks its clock counted (a SENSORS counter jump)"]


def test_lost_telemetry_a_dead_recorder_and_lost_log_frames_are_named():
    report = {**COMPLETE,
              "telemetry": {"ctrl": {"rows_recorded": 8000, "rows_dropped": 6800, "recorder_exit": "was killed by SIGKILL",
                                     "lost_from_t_s": 0.6}},
              "can_log": {"path": "bus.blf", "frames_dropped": 36128, "write_error": "the recorder process was killed"}}
    assert incomplete_reasons(report) == [
        "telemetry ctrl: 6800 of 8000 rows lost",
        "telemetry ctrl: the recorder process was killed by SIGKILL (rows lost from t = 0.600 s)",
        "CAN log bus.blf: 36128 frames not logged (the recorder process was killed)",
    ]


def test_incomplete_ranks_below_fault_and_interrupted_and_above_fail():
    assert VERDICTS == ("PASS", "FAIL", "INCOMPLETE", "INTERRUPTED", "FAULT")
    assert verdict(["criterion"], [], False, ["short"]) == "INCOMPLETE"
    assert verdict([], ["trip"], True, ["short"]) == "FAULT"


def test_a_replay_names_a_cut_log_and_a_run_that_lost_log_frames():
    from hil.results.completeness import replay_incomplete_reasons

    assert replay_incomplete_reasons(COMPLETE, 4000) == []
    assert replay_incomplete_reasons({**COMPLETE, "ticks_planned": 5000}, 4000) == []  # the run's own verdict
    assert replay_incomplete_reasons(COMPLETE, 1999) == [
        "the log ends early: it holds 1999 of the run's 4000 ticks (truncated?)"]
    lost = {**COMPLETE, "can_log": {"path": "bus.blf", "frames_dropped": 12, "write_error": ""}}
    assert replay_incomplete_reasons(lost, 4000) == ["the run: CAN log bus.blf: 12 frames not logged"]
