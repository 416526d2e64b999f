"""The paper's Table-1 style comparison of controllers run on the same scenario.

Rows are controllers, columns the speed-tracking metrics of `hil.results.metrics.compute_metrics`
(η_1 = ω_m − ω_ref):
    RMSE η_1            rmse_speed               [rad/s]
    mean |η_1|          mean_abs_speed_error     [rad/s]
    final |η_1|         final_abs_speed_error    [rad/s]  (max over the final window)
    convergence time    settling_time            [s]      (— = did not settle)
    overshoot           overshoot                [%]

and, under it, the plant-truth comparison of TRUTH_COLUMNS (docs/scenarios.md, "Truth metrics").
"""

from __future__ import annotations

from collections.abc import Mapping

#: (metrics key, column header, format)
COLUMNS = (
    ("rmse_speed", "RMSE η_1 [rad/s]", "{:.4g}"),
    ("mean_abs_speed_error", "mean |η_1| [rad/s]", "{:.4g}"),
    ("final_abs_speed_error", "final |η_1| [rad/s]", "{:.4g}"),
    ("settling_time", "convergence time [s]", "{:.4g}"),
    ("overshoot", "overshoot [%]", "{:.3g}"),
)


#: the plant-truth comparison under it (hil.results.truth): what the machine did, errors named by what they compare
TRUTH_COLUMNS = (
    ("rmse_speed_vs_sp_true", "RMSE vs command [rad/s]", "{:.4g}"),
    ("rmse_speed_vs_ref_true", "RMSE vs shaped ref [rad/s]", "{:.4g}"),
    ("load_peak_dev_true", "load peak [rad/s]", "{:.4g}"),
    ("load_recovery_time_true", "recovery [s]", "{:.3g}"),
    ("load_residual_true", "load residual [rad/s]", "{:.3g}"),
    ("u_q_limit_cycle_amplitude", "u_q limit cycle [V]", "{:.3g}"),
    ("peak_i_over_trip_true", "peak i / trip", "{:.3g}"),
    ("verdict", "verdict", "{}"),
)


def _cell(metrics: Mapping, key: str, fmt: str) -> str:
    value = metrics.get(key)
    return "—" if value is None else fmt.format(value)


def comparison_rows(metrics_by_controller: Mapping[str, Mapping], columns=COLUMNS) -> list[list[str]]:
    """Header row then one row of formatted cells per controller, in the mapping's order (— where a value is null)."""
    rows = [["controller", *(header for _, header, _ in columns)]]
    for name, metrics in metrics_by_controller.items():
        rows.append([name, *(_cell(metrics, key, fmt) for key, _, fmt in columns)])
    return rows


def comparison_table(metrics_by_controller: Mapping[str, Mapping], title: str = "", columns=COLUMNS) -> str:
    """A fixed-width text table (Table-1 style by default, TRUTH_COLUMNS for the truth); `title` is printed above it."""
    rows = comparison_rows(metrics_by_controller, columns)
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = [title] if title else []
    for n, row in enumerate(rows):
        lines.append("  ".join(cell.ljust(w) if i == 0 else cell.rjust(w) for i, (cell, w) in enumerate(zip(row, widths))))
        if n == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines) + "\n"
