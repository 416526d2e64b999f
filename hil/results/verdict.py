"""Pass/fail of a run: its scenario's [criteria], the default drive-health set and, in real time, the timing default.

A criterion bounds one metric of hil.results.catalog: `max_<metric>` from above, `min_<metric>` from
below.  Unless a scenario says `drive_health = false` in [criteria], every run is also judged by
the DRIVE-HEALTH set (docs/scenarios.md gives the reasons); a key the scenario sets replaces the
default's bound:

    max_u_q_limit_cycle_amplitude     = 0.02 · u_dc/√3    no sustained voltage oscillation on the steady window
    max_torque_limit_cycle_amplitude  = 0.05 · τ_rated    no sustained torque oscillation on the steady window
    max_peak_i_over_trip_true         = 0.8               peak true current at most 80 % of the trip level
    max_final_abs_speed_error_vs_sp_true = 0.01 · ω_max   final true speed within 1 % of top speed of the command

A trip is not a criterion: it is the FAULT verdict, which outranks FAIL.
"""

from __future__ import annotations

import math
from typing import Mapping

from hil.results.catalog import METRICS, criterion_keys

#: criterion key -> the metric it bounds (from above for max_ keys, from below for min_ keys)
CRITERIA = {key: spec.name for spec in METRICS.values() for key in criterion_keys(spec)}

#: criteria every real-time run is judged by unless its scenario's [criteria] sets them: a bench that
#: misses more than 1 % of its deadlines does not hold its period (max_lateness_p99_us is there to tighten it)
REALTIME_DEFAULTS = {"max_deadline_miss_fraction": 0.01}

#: the drive-health set: criterion key -> (fraction, what of the machine it is a fraction of)
DRIVE_HEALTH = {
    "max_u_q_limit_cycle_amplitude": (0.02, "u_dc/√3"),
    "max_torque_limit_cycle_amplitude": (0.05, "τ_rated"),
    "max_peak_i_over_trip_true": (0.8, "the trip level"),
    "max_final_abs_speed_error_vs_sp_true": (0.01, "ω_max"),
}

#: the verdict of a run: passed its criteria / ran but failed one / did not run or see all it planned
#: (hil.results.completeness) / ended early by a signal (not judged: the ticks it ran are reported) /
#: a fault latched or a process died. Ranked in reverse: FAULT is never hidden by another verdict.
VERDICTS = ("PASS", "FAIL", "INCOMPLETE", "INTERRUPTED", "FAULT")

#: criteria that only mean something for one controller (the command filter is the backstepping law's)
ONLY_FOR = {"max_e1_over_w1": "backstepping"}


def drive_health_criteria(pars) -> dict[str, float]:
    """The DRIVE-HEALTH bounds for a machine (plant_emulator.params.PmsmPars: u_dc, tau_rated, omega_m_max)."""
    of = {"u_dc/√3": pars.u_dc / math.sqrt(3.0), "τ_rated": pars.tau_rated, "the trip level": 1.0,
          "ω_max": pars.omega_m_max}
    return {key: fraction * of[what] for key, (fraction, what) in DRIVE_HEALTH.items()}


def _reason(key: str) -> str:
    fraction, what = DRIVE_HEALTH[key]
    return f"drive-health default: {100 * fraction:g} % of {what}"


def evaluate(criteria: Mapping[str, float], metrics: Mapping, defaults: Mapping[str, float] | None = None) -> list[str]:
    """The failed criteria as readable lines naming metric, value and bound; empty when the run passed.

    A metric that could not be computed (None, e.g. a speed that never settled) fails a bound the
    scenario set; a drive-health default (a key of `defaults` the scenario did not set) is not
    applied to a metric the run does not define (no steady window: a sine set-point).  A criterion
    that does not apply to `metrics["controller"]` is skipped.
    """
    defaults = defaults or {}
    failures = []
    for key, bound in {**defaults, **criteria}.items():
        if ONLY_FOR.get(key, metrics.get("controller")) != metrics.get("controller"):
            continue
        metric = CRITERIA[key]
        value = metrics.get(metric)
        is_default = key in defaults and key not in criteria
        why = f"{key}, {_reason(key)}" if is_default else key
        if value is None:
            if not is_default:
                failures.append(f"{metric} unavailable (criterion {key} = {bound})")
        elif key.startswith("min_") and value < bound:
            failures.append(f"{metric} = {value:.6g} < {bound:.6g} ({why})")
        elif not key.startswith("min_") and value > bound:
            failures.append(f"{metric} = {value:.6g} > {bound:.6g} ({why})")
    return failures


def effective_criteria(criteria: Mapping[str, float], mode: str) -> dict[str, float]:
    """The scenario's criteria plus, in real time, REALTIME_DEFAULTS for the ones it does not set."""
    out = dict(REALTIME_DEFAULTS) if mode == "realtime" else {}
    out.update(criteria)
    return out


def scenario_defaults(scenario) -> dict[str, float]:
    """The drive-health bounds of the scenario's true machine, or none when its [criteria] turn them off."""
    return drive_health_criteria(scenario.plant.true_pars) if scenario.drive_health else {}


def judge(scenario, metrics: Mapping, mode: str = "offline") -> tuple[dict[str, float], list[str]]:
    """(every bound the run was judged by, the failed ones): the scenario's criteria, its drive-health
    defaults (those on a metric the run defines) and, for a bus run in `mode` "realtime", REALTIME_DEFAULTS.  A run with `faults` (a trip) is
    the FAULT verdict: the defaults are not listed on top of it."""
    criteria = effective_criteria(scenario.criteria, mode)
    defaults = {} if metrics.get("faults") else scenario_defaults(scenario)
    applied = {k: v for k, v in defaults.items() if k in criteria or metrics.get(CRITERIA[k]) is not None}
    return {**applied, **criteria}, evaluate(criteria, metrics, defaults)


def verdict(failures: list[str], faults: list[str], interrupted: bool, incomplete: list[str] = ()) -> str:
    """One of VERDICTS: FAULT before INTERRUPTED before INCOMPLETE before FAIL before PASS."""
    if faults:
        return "FAULT"
    if interrupted:
        return "INTERRUPTED"
    if incomplete:
        return "INCOMPLETE"
    return "FAIL" if failures else "PASS"
