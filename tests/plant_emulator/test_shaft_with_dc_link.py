"""[plant.shaft] and [plant.dc_link] together: the compiled offline loop (rk4_sample with the shaft's states, the
DC link's dc_link_sample and the law's measured u_dc) and the Python faces give the same floats."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil.config.scenario import load_scenario
from hil.engine.sil import run_sil
from tests.plant_emulator.test_dc_link import CHOPPER, SMALL_C, STOP
from tests.plant_emulator.test_shaft import J_L, K


@pytest.mark.parametrize("controller", ["backstepping", "cascade-pi"])
def test_the_shaft_and_the_dc_link_together_give_the_same_floats_compiled_and_on_the_python_path(controller):
    """test_dc_link's regenerative stop (470 µF, the 50-Ω chopper, a 2-µs dead time: ΔU follows u_dc) with
    test_shaft's 80-Hz coupling to J_L = 2 J with damping and backlash: every trace column bit for bit; the shaft
    swings (slip) and the load side's kinetic energy reaches the link (the chopper engages)."""
    shaft = {"plant.shaft.load_inertia_kg_m2": J_L, "plant.shaft.stiffness_nm_per_rad": K,
             "plant.shaft.damping_nm_s_per_rad": 0.3, "plant.shaft.backlash_rad": 0.01}
    scenario = load_scenario("scenarios/speed-step.toml", {**STOP, **SMALL_C, **CHOPPER, **shaft,
                                                           "plant.inverter.dead_time_s": 2e-6})
    compiled, python = run_sil(scenario, controller, compiled=True), run_sil(scenario, controller, compiled=False)
    assert (compiled.sil_path, python.sil_path) == ("compiled", "python")
    for name in python.traces:
        assert np.array_equal(np.asarray(compiled.traces[name]), np.asarray(python.traces[name]), equal_nan=True), name
    slip = np.asarray(python.traces["omega_m_true"]) - np.asarray(python.traces["omega_L_true"])
    assert np.abs(slip).max() > 0.1  # not a rigid run
    u_max = np.asarray(python.traces["u_max"])
    assert u_max[0] == 540.0 / math.sqrt(3.0) and 690.0 / math.sqrt(3.0) < u_max.max() < 703.0 / math.sqrt(3.0)
