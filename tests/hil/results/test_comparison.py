"""The plant-truth comparison under `simulate --compare`'s Table 1."""

from hil.results.comparison import TRUTH_COLUMNS, comparison_rows, comparison_table


def test_truth_rows_name_what_each_error_compares_and_dash_a_law_that_never_recovered():
    metrics = {
        "backstepping": {"rmse_speed_vs_sp_true": 17.8, "rmse_speed_vs_ref_true": 1.326, "load_peak_dev_true": 11.1,
                         "load_recovery_time_true": 0.057, "load_residual_true": 1.25e-4,
                         "u_q_limit_cycle_amplitude": 2e-8, "peak_i_over_trip_true": 0.648, "verdict": "PASS"},
        "backstepping-tuned-k20": {"rmse_speed_vs_sp_true": 18.13, "rmse_speed_vs_ref_true": 3.916, "load_peak_dev_true": 5.957,
                                   "load_recovery_time_true": None, "load_residual_true": 5.51,
                                   "u_q_limit_cycle_amplitude": 1e-7, "peak_i_over_trip_true": 0.492, "verdict": "FAIL"},
    }
    rows = comparison_rows(metrics, TRUTH_COLUMNS)
    assert rows[0][1:3] == ["RMSE vs command [rad/s]", "RMSE vs shaped ref [rad/s]"]
    assert rows[2] == ["backstepping-tuned-k20", "18.13", "3.916", "5.957", "—", "5.51", "1e-07", "0.492", "FAIL"]
    lines = comparison_table(metrics, "plant truth", TRUTH_COLUMNS).splitlines()
    assert lines[0] == "plant truth" and len({len(line) for line in lines[1:]}) == 1
