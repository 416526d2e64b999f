"""Nothing compiles inside a run: the built-in laws' kernels are compiled (or loaded from numba's cache)
before a run's first tick, then sealed (controllers.compiled.seal).

`warm_up_controllers()` steps a throwaway controller of each built-in class (default gains, the default
machine) for two ticks, which compiles every kernel their faces call with the argument types a run
passes (floats, bools); the plant's kernels warm up in plant_emulator.plant.Plant. Once per process;
interpreted (NUMBA_DISABLE_JIT=1) it does nothing. docs/timing.md has the cold and warm costs.
"""

from __future__ import annotations

from controllers.compiled import JIT_DISABLED, seal
from controllers.foc_backstepping import backstepping_law
from controllers.foc_cascade_pi import cascade_pi_law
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
    seal(backstepping_law, cascade_pi_law)
    _warm = True
