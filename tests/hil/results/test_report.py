"""Run reports: the terminal table carries units (none after n/a), JSON has no NaN."""

import json
import math

from hil.results.report import table, to_json


def test_table_aligns_values_with_their_units():
    lines = table({"rmse_speed": 0.74853, "lateness_p50_us": 0.44, "lateness_p99_us": None,
                   "faults": [], "timing": {"nested": 1}}).splitlines()
    assert lines == ["  rmse_speed       0.7485 rad/s", "  lateness_p50_us  0.44 µs", "  lateness_p99_us  n/a",
                     "  faults           none"]


def test_json_has_null_for_non_finite_values_at_any_depth():
    out = json.loads(to_json({"a": math.nan, "b": [math.inf, 1.0], "c": {"d": -math.inf}}))
    assert out == {"a": None, "b": [None, 1.0], "c": {"d": None}}
