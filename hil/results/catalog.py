"""Every metric a run report carries: its unit and its direction (which way is better).

The one table the criteria (hil.results.verdict), the report's units (hil.results.report) and the
docs read.  Direction "lower": smaller is better, bounded by `max_<metric>`; "higher": bounded by
`min_<metric>`; "band" (a frequency: neither end is better): both keys.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class MetricSpec:
    """One metric: the report key `name`, its SI `unit` ("" for a ratio) and its `direction`."""

    name: str
    unit: str
    direction: str


DIRECTIONS = ("lower", "higher", "band")

_TABLE = (
    # controller view (hil.results.metrics)
    ("rmse_speed", "rad/s", "lower"), ("mean_abs_speed_error", "rad/s", "lower"),
    ("final_abs_speed_error", "rad/s", "lower"), ("settling_time", "s", "lower"), ("overshoot", "%", "lower"),
    ("rmse_speed_est", "rad/s", "lower"), ("max_e1_over_w1", "", "lower"), ("peak_abs_u", "V", "lower"),
    ("saturated_fraction", "", "lower"),
    # plant truth (hil.results.truth)
    ("rmse_speed_vs_sp_true", "rad/s", "lower"), ("rmse_speed_vs_ref_true", "rad/s", "lower"),
    ("final_abs_speed_error_vs_sp_true", "rad/s", "lower"), ("final_abs_speed_error_vs_ref_true", "rad/s", "lower"),
    ("ref_lag_rms", "rad/s", "lower"), ("ref_lag_max", "rad/s", "lower"),
    ("load_peak_dev_true", "rad/s", "lower"), ("load_iae_true", "rad", "lower"),
    ("load_recovery_time_true", "s", "lower"), ("load_residual_true", "rad/s", "lower"),
    ("load_ripple_at_f_true", "rad/s", "lower"), ("steady_window_s", "s", "higher"),
    ("speed_ripple_pp_true", "rad/s", "lower"), ("torque_ripple_std", "N·m", "lower"), ("u_q_ac_rms", "V", "lower"),
    ("u_q_limit_cycle_hz", "Hz", "band"), ("u_q_limit_cycle_amplitude", "V", "lower"),
    ("torque_limit_cycle_hz", "Hz", "band"), ("torque_limit_cycle_amplitude", "N·m", "lower"),
    ("peak_abs_i_true", "A", "lower"), ("peak_i_over_trip_true", "", "lower"),
    # bus and timing (hil.results.report)
    ("deadline_misses", "", "lower"), ("deadline_miss_fraction", "", "lower"), ("lateness_p50_us", "µs", "lower"),
    ("lateness_p99_us", "µs", "lower"), ("lateness_max_us", "µs", "lower"), ("frames_lost", "", "lower"),
)

#: metric name -> MetricSpec, in report order
METRICS = {name: MetricSpec(name, unit, direction) for name, unit, direction in _TABLE}


def criterion_keys(spec: MetricSpec) -> tuple[str, ...]:
    """The [criteria] keys that bound `spec`: max_<name> and/or min_<name> (max_e1_over_w1 is its own key)."""
    if spec.name.startswith("max_"):
        return (spec.name,)
    keys = {"lower": ("max_",), "higher": ("min_",), "band": ("min_", "max_")}[spec.direction]
    return tuple(prefix + spec.name for prefix in keys)
