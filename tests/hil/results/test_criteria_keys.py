"""[criteria] as a scenario file spells it: every metric's key, clear errors, the drive-health switch."""

import pytest

from hil.config.scenario import load_scenario
from hil.errors import ConfigError


def _scenario(criteria: dict):
    return load_scenario("speed-step", {"criteria": criteria})


def test_truth_criteria_parse_and_the_drive_health_set_is_on_unless_switched_off():
    s = _scenario({"max_u_q_limit_cycle_amplitude": 2.0, "min_steady_window_s": 0.3})
    assert dict(s.criteria) == {"max_u_q_limit_cycle_amplitude": 2.0, "min_steady_window_s": 0.3}
    assert s.drive_health is True
    assert _scenario({"drive_health": False}).drive_health is False


@pytest.mark.parametrize("key, hint", [
    ("max_u_q_limit_cycle_amplitud", "did you mean 'criteria.max_u_q_limit_cycle_amplitude'?"),
    ("max_load_dip_true", "load_dip_true was renamed: write 'criteria.max_load_peak_dev_true'"),
    ("min_rmse_speed", "did you mean 'criteria.max_rmse_speed'?"),
    ("max_happiness", "a criterion is max_<metric> or min_<metric>"),
])
def test_an_unknown_criterion_names_the_key_and_what_to_write(key, hint):
    with pytest.raises(ConfigError) as err:
        _scenario({key: 1.0})
    assert f"criteria.{key}" in str(err.value) and "unknown criterion" in str(err.value)
    assert hint in str(err.value)


def test_a_negative_bound_is_refused():
    with pytest.raises(ConfigError, match="criteria.max_peak_i_over_trip_true"):
        _scenario({"max_peak_i_over_trip_true": -1.0})
