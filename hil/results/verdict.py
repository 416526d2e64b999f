"""Pass/fail of a run against the scenario's [criteria]: each criterion is an upper bound on one metric."""

from __future__ import annotations

from typing import Mapping


#: criterion key -> metric it bounds from above
CRITERIA = {
    "max_final_abs_speed_error": "final_abs_speed_error",
    "max_rmse_speed": "rmse_speed",
    "max_mean_abs_speed_error": "mean_abs_speed_error",
    "max_settling_time": "settling_time",
    "max_overshoot": "overshoot",
    "max_e1_over_w1": "max_e1_over_w1",
    "max_peak_abs_u": "peak_abs_u",
    "max_saturated_fraction": "saturated_fraction",
    "max_deadline_misses": "deadline_misses",
    "max_deadline_miss_fraction": "deadline_miss_fraction",
    "max_lateness_p99_us": "lateness_p99_us",
    "max_frames_lost": "frames_lost",
}


#: criteria every real-time run is judged by unless its scenario's [criteria] sets them: a bench that
#: misses more than 1 % of its deadlines does not hold its period (max_lateness_p99_us is there to tighten it)
REALTIME_DEFAULTS = {"max_deadline_miss_fraction": 0.01}

#: the verdict of a run: passed its criteria / ran but failed one / did not run or see all it planned
#: (hil.results.completeness) / ended early by a signal (not judged: the ticks it ran are reported) /
#: a fault latched or a process died. Ranked in reverse: FAULT is never hidden by another verdict.
VERDICTS = ("PASS", "FAIL", "INCOMPLETE", "INTERRUPTED", "FAULT")

#: criteria that only mean something for one controller (the command filter is the backstepping law's)
ONLY_FOR = {"max_e1_over_w1": "backstepping"}


def evaluate(criteria: Mapping[str, float], metrics: Mapping) -> list[str]:
    """The failed criteria as readable lines; empty when the run passed.

    A metric that could not be computed (None, e.g. a speed that never settled) fails its bound;
    a criterion that does not apply to `metrics["controller"]` is skipped.
    """
    failures = []
    for key, bound in criteria.items():
        if ONLY_FOR.get(key, metrics.get("controller")) != metrics.get("controller"):
            continue
        metric = CRITERIA[key]
        value = metrics.get(metric)
        if value is None:
            failures.append(f"{metric} unavailable (criterion {key} = {bound})")
        elif value > bound:
            failures.append(f"{metric} = {value:.6g} > {bound:.6g} ({key})")
    return failures


def effective_criteria(criteria: Mapping[str, float], mode: str) -> dict[str, float]:
    """The scenario's criteria plus, in real time, REALTIME_DEFAULTS for the ones it does not set."""
    out = dict(REALTIME_DEFAULTS) if mode == "realtime" else {}
    out.update(criteria)
    return out


def verdict(failures: list[str], faults: list[str], interrupted: bool, incomplete: list[str] = ()) -> str:
    """One of VERDICTS: FAULT before INTERRUPTED before INCOMPLETE before FAIL before PASS."""
    if faults:
        return "FAULT"
    if interrupted:
        return "INTERRUPTED"
    if incomplete:
        return "INCOMPLETE"
    return "FAIL" if failures else "PASS"
