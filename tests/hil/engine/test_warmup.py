"""The controllers' warm-up compiles what a run calls, the DC link's measured u_dc included."""

from __future__ import annotations

import pytest

from controllers.compiled import JIT_DISABLED
from controllers.foc_backstepping import backstepping_with_voltage
from controllers.foc_cascade_pi import cascade_pi_with_voltage
from controllers.foc_common import voltage_constants
from hil.config.controllers import build_controller
from hil.engine.warmup import BUILT_IN, warm_up_controllers
from plant_emulator.params import default_pmsm

VOLTAGE_KERNELS = (voltage_constants, backstepping_with_voltage, cascade_pi_with_voltage)


@pytest.mark.skipif(JIT_DISABLED, reason="interpreted: nothing compiles")
def test_a_measured_u_dc_compiles_nothing_after_the_warm_up():
    """A DC_LINK frame's u_dc (set_u_dc) ran voltage_constants and the law's with_voltage kernel for the first time
    inside the run: 47–87 ms once per process at the controller's first answer, longer than the plant's 50-ms
    hand-shake repeat (under load seconds: ~60 queued repeats). After the warm-up each has its signature and a
    run's set_u_dc adds none."""
    warm_up_controllers(1e-3)
    compiled = [len(k.signatures) for k in VOLTAGE_KERNELS]
    assert all(n >= 1 for n in compiled), compiled
    for name in BUILT_IN:
        controller = build_controller(name, default_pmsm(), {}, 1e-3)
        controller.step(1.0, -0.5, 0.3, 10.0, 20.0, 100.0, 1e-3)
        controller.set_u_dc(324.0)
        controller.step(1.0, -0.5, 0.3, 10.0, 20.0, 100.0, 1e-3)
    assert [len(k.signatures) for k in VOLTAGE_KERNELS] == compiled
