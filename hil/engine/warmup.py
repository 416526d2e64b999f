"""Nothing compiles inside a run: the kernels a run calls are compiled (or loaded from numba's cache)
before its first tick, then sealed (controllers.compiled.seal).

`warm_up_controllers()` steps a throwaway controller of each built-in class (default gains, the default
machine) for two ticks and hands it a measured u_dc (`set_u_dc`, a DC_LINK frame's), which compiles every
kernel their faces call with the argument types a run passes (floats, bools), and the set-point profiles (one value and a column) and the prefilter; the
plant's kernels warm up in plant_emulator.plant.Plant. The compiled offline loop's kernel warms up with
the loop (hil.engine.sil_loop.warm_up_loop, which run_sil calls before its first tick: it builds a
ControlTask, and control_task imports this module). Once per process each; interpreted
(NUMBA_DISABLE_JIT=1) they do nothing. docs/timing.md has the cold and warm costs.
"""

from __future__ import annotations

import numpy as np

from controllers.compiled import JIT_DISABLED, seal
from controllers.foc_backstepping import backstepping_face
from controllers.foc_cascade_pi import cascade_pi_face
from controllers.prefilter import PrefilterPars, SpeedPrefilter, prefilter_step
from controllers.reference import (RampSetpoint, SineSetpoint, StepSetpoint, TableSetpoint, setpoint_column,
                                   setpoint_value, setpoint_values)
from hil.config.controllers import build_controller
from plant_emulator.params import default_pmsm

#: the built-in controllers whose kernels a run may call
BUILT_IN = ("backstepping", "cascade-pi")
_warm = False


def warm_up_controllers(ts_s: float = 1e-3) -> None:
    """Compile or load the built-in laws' kernels and seal them (see the module docstring)."""
    global _warm
    if _warm or JIT_DISABLED:
        return
    nominal = default_pmsm()
    for name in BUILT_IN:
        controller = build_controller(name, nominal, {}, ts_s)
        for _ in range(2):
            controller.step(1.0, -0.5, 0.3, 10.0, 20.0, 100.0, ts_s)
        controller.set_u_dc(400.0)  # a DC_LINK frame's measured u_dc: voltage_constants and the law's with_voltage
    for setpoint in (StepSetpoint(0.1, 0.0, 1.0), RampSetpoint(0.0, 1.0, 0.0, 1.0), SineSetpoint(0.0, 1.0, 1.0),
                     TableSetpoint((0.0, 1.0), (0.0, 1.0))):
        setpoint.value(0.5)
        setpoint_column(setpoint, np.array((0.0, 0.5)))
    SpeedPrefilter(PrefilterPars()).step(1.0, ts_s)
    seal(backstepping_face, cascade_pi_face, setpoint_value, setpoint_values, prefilter_step)
    _warm = True
