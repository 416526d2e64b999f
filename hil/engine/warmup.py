"""Nothing compiles inside a run: the kernels a run calls are compiled (or loaded from numba's cache)
before its first tick, then sealed (controllers.compiled.seal).

`warm_up_controllers()` steps a throwaway controller of each built-in class (default gains, the default
machine) for two ticks, which compiles every kernel their faces call with the argument types a run
passes (floats, bools), and the set-point profiles and the prefilter; the plant's kernels warm up in
plant_emulator.plant.Plant. `warm_up_loop()` runs the compiled offline loop (hil.engine.sil_loop.run_ticks)
for a few ticks of each built-in law on a throwaway scenario. Once per process each; interpreted
(NUMBA_DISABLE_JIT=1) they do nothing. docs/timing.md has the cold and warm costs.
"""

from __future__ import annotations

from controllers.compiled import JIT_DISABLED, seal
from controllers.foc_backstepping import backstepping_law
from controllers.foc_cascade_pi import cascade_pi_law
from controllers.prefilter import PrefilterPars, SpeedPrefilter, prefilter_step
from controllers.reference import RampSetpoint, SineSetpoint, StepSetpoint, TableSetpoint, setpoint_value
from hil.config.controllers import build_controller
from plant_emulator.params import default_pmsm

#: the built-in controllers whose kernels a run may call
BUILT_IN = ("backstepping", "cascade-pi")
#: the throwaway scenario `warm_up_loop` runs (every part of the loop on: frame loss, extra delay, encoder)
_LOOP_SCENARIO = {
    "run": {"duration": 0.01, "ts": 0.001},
    "reference": {"profile": "step", "t_step": 0.002, "initial": 0.0, "final": 10.0},
    "plant": {"sensors": {"encoder_counts": 2048, "speed_source": "encoder"}},
    "faults": {"frame_loss": 0.1, "extra_delay_s": 0.001},
}
_warm = False
_warm_loop = False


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
    for setpoint in (StepSetpoint(0.1, 0.0, 1.0), RampSetpoint(0.0, 1.0, 0.0, 1.0), SineSetpoint(0.0, 1.0, 1.0),
                     TableSetpoint((0.0, 1.0), (0.0, 1.0))):
        setpoint.value(0.5)
    SpeedPrefilter(PrefilterPars()).step(1.0, ts_s)
    seal(backstepping_law, cascade_pi_law, setpoint_value, prefilter_step)
    _warm = True


def warm_up_loop() -> None:
    """Compile or load the compiled offline loop's kernel and seal it (see the module docstring)."""
    global _warm_loop
    if _warm_loop or JIT_DISABLED:
        return
    from hil.config.scenario import parse_scenario
    from hil.engine.control_task import ControlTask
    from hil.engine.sil_loop import CompiledLoop, run_ticks
    from hil.results.trace import TraceBuffer
    from plant_emulator.plant import TRUTH_SIGNALS, Plant

    scenario = parse_scenario(_LOOP_SCENARIO, "<warm-up>")
    for name in BUILT_IN:
        task = ControlTask(scenario, name)
        plant = Plant(scenario.plant, scenario.run.seed, scenario.faults.frame_loss)
        loop = CompiledLoop(task, plant, 4)
        loop.load(0.0, 0.0)
        loop.run(0, 4, TraceBuffer(4, TRUTH_SIGNALS))
    seal(run_ticks)
    _warm_loop = True
