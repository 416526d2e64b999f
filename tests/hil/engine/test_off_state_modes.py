"""The inverter's off-state at speed: a DISABLE, a controller fault and a watchdog trip at every speed up
to the voltage limit leave the motor coasting — no current beyond what was flowing, no trip — offline and
over the bus in lockstep (python-can's virtual bus, hil.engine.loops, as `up` runs it embedded).

Before the pulse-inhibit model every zero-voltage state was an active short circuit: a DISABLE at 80 rad/s
drove 17.4 A into the 13.68-A over-current trip (docs/plant.md, "Safe state").
"""

from __future__ import annotations

import itertools
import math
import threading
import time
import tomllib
from pathlib import Path

import can
import pytest

from controllers import ControllerFault
from drivers.protocol import Codec, Command, Fault, Msg, NodeState
from hil.config.plant import node_cfg_from_scenario
from hil.config.scenario import parse_scenario
from hil.engine import control_task
from hil.engine.controller_node import ControllerNode
from hil.engine.loops import run_lockstep, run_node
from hil.engine.sil import run_sil
from plant_emulator.node import PlantNode

ROOT = Path(__file__).resolve().parents[3]
SPEEDS = (40.0, 80.0, 150.0, 180.0)  # rad/s; the voltage limit is near 190 rad/s without load
T_OFF = 0.8  # s: the speed has settled by then
DURATION = 1.1
_channels = itertools.count()


def scenario_at(speed: float):
    data = tomllib.loads((ROOT / "scenarios" / "speed-step.toml").read_text())
    data["run"]["duration"] = DURATION
    data["reference"]["final"] = speed
    data["load"] = {"profile": "constant", "torque": 0.0}
    data.pop("criteria", None)
    return parse_scenario(data, f"<speed-step at {speed} rad/s, no load>")


#: plant periods with exactly zero current after which the off-state has settled (the diodes conduct no more)
SETTLED_PERIODS = 3


class Watch:
    """Plant hook: the largest |i_dq| and the speed from T_OFF on, and the currents at the end; `settled` is set
    once the current has been exactly zero for SETTLED_PERIODS plant periods after T_OFF."""

    def __init__(self, at_off=None) -> None:
        self.at_off = at_off
        self.settled = threading.Event()
        self._zero_periods = 0
        self.fired = False
        self.i_at_off = self.omega_at_off = None
        self.i_peak_after = 0.0
        self.last = (0.0, 0.0, 0.0)

    def __call__(self, node, t_s: float, tau_load: float) -> None:
        m = node.model
        i = math.hypot(m.i_d, m.i_q)
        if t_s >= T_OFF and not self.fired:
            self.fired = True
            self.i_at_off, self.omega_at_off = i, m.omega_m
            if self.at_off is not None:
                self.at_off()
        if self.fired:
            self.i_peak_after = max(self.i_peak_after, i)
        self.last = (m.i_d, m.i_q, m.omega_m)
        self._zero_periods = self._zero_periods + 1 if self.fired and m.i_d == 0.0 == m.i_q else 0
        if self._zero_periods >= SETTLED_PERIODS:
            self.settled.set()


def lockstep(scenario, watch: Watch, *, lockstep_timeout_s: float = 10.0, box: dict | None = None):
    """The scenario in lockstep over a fresh virtual channel, as `up` runs it embedded; `box` gets the
    controller node ("node") and a host bus on the same channel ("bus") before the run starts."""
    name = f"off-state-{next(_channels)}"
    ctrl_bus, plant_bus, host_bus = (can.Bus(interface="virtual", channel=name) for _ in range(3))
    plant = PlantNode(plant_bus, scenario.plant,
                      node_cfg_from_scenario(scenario, lockstep_timeout_s=lockstep_timeout_s), hooks=(watch,))
    stop = threading.Event()
    thread = threading.Thread(target=run_node, args=(plant, "lockstep", stop), daemon=True)
    node = ControllerNode(ctrl_bus, Codec(1), scenario, peer_timeout_s=10.0, plant_alive=thread.is_alive)
    if box is not None:
        box.update(node=node, bus=host_bus)
    thread.start()
    node.enable()
    try:
        run_lockstep(node, node.stop_event.is_set)
        # the plant goes on after the controller's run: a tripped one waits lockstep_timeout_s for each period's
        # answer, then runs it at 0 V, so it coasts a period per timeout; until the off-state has settled
        deadline = time.monotonic() + 120.0
        while thread.is_alive() and not watch.settled.wait(0.05) and time.monotonic() < deadline:
            pass
    finally:
        node.shutdown()
        stop.set()
        thread.join(10.0)
        for bus in (ctrl_bus, plant_bus, host_bus):
            bus.shutdown()
    return node, plant


def assert_coasted(watch: Watch, plant_faults, i_trip: float) -> None:
    assert watch.fired and watch.omega_at_off > 0.9 * 40.0 * 0.5
    # the command takes effect from the next period (ZOH), then the diodes only take current out: no more
    # current than was flowing (an active short circuit would drive 10–24 A here)
    assert watch.i_peak_after <= watch.i_at_off + 0.5 < i_trip
    assert watch.last[0] == 0.0 and watch.last[1] == 0.0  # the current died out and stays exactly zero
    assert watch.last[2] > 0.8 * watch.omega_at_off  # coasting: friction only, no short-circuit braking
    assert not plant_faults & (Fault.OVERCURRENT | Fault.OVERSPEED)


@pytest.mark.parametrize("speed", SPEEDS)
def test_disable_at_speed_over_the_bus_lets_the_motor_coast(speed):
    scenario = scenario_at(speed)
    host = {}

    def disable() -> None:
        codec = Codec(1)
        data = codec.encode(Msg.HOST_COMMAND, {"command": int(Command.DISABLE), "controller": 0, "omega_m_ref": 0.0})
        host["bus"].send(can.Message(arbitration_id=codec.ids[Msg.HOST_COMMAND], data=data, is_extended_id=False))

    watch = Watch(disable)
    node, plant = lockstep(scenario, watch, box=host)
    assert plant.state_at_stop is NodeState.DISABLED and plant.faults == Fault(0) and node.fault_log == []
    assert abs(watch.omega_at_off - speed) < 0.05 * speed
    assert_coasted(watch, plant.faults, scenario.plant.true_pars.i_trip)


@pytest.mark.parametrize("speed", SPEEDS)
def test_a_controller_fault_at_speed_lets_the_motor_coast_offline_and_on_the_bus(speed, monkeypatch):
    scenario = scenario_at(speed)
    real_step = control_task.ControlTask.step

    def failing_step(self, t_s, *measurement):
        if t_s >= T_OFF:
            raise ControllerFault("u_q", math.nan)
        return real_step(self, t_s, *measurement)

    monkeypatch.setattr(control_task.ControlTask, "step", failing_step)
    offline = run_sil(scenario, compiled=False)  # the fault is injected through the Python face
    assert [f.split(": ", 1)[1] for f in offline.metrics["faults"]] == [
        "controller fault: u_q = nan is not finite (reset the controller)"]
    k = round(T_OFF / scenario.run.ts_s)
    i_true = [math.hypot(d, q) for d, q in zip(offline.traces["i_d_true"], offline.traces["i_q_true"])]
    assert len(i_true) == k  # the trace holds the ticks the controller ran

    watch = Watch()
    node, plant = lockstep(scenario, watch)
    assert node.faults & Fault.NONFINITE and any("u_q = nan" in f for f in node.fault_log)
    assert abs(watch.omega_at_off - speed) < 0.05 * speed
    assert_coasted(watch, plant.faults, scenario.plant.true_pars.i_trip)


@pytest.mark.parametrize("speed", SPEEDS)
def test_a_watchdog_trip_at_speed_lets_the_motor_coast(speed):
    scenario = scenario_at(speed)
    box = {}

    def silence_controller() -> None:
        box["node"].stop_event.set()  # the controller stops answering mid-run

    watch = Watch(silence_controller)
    node, plant = lockstep(scenario, watch, lockstep_timeout_s=1.0, box=box)
    assert plant.faults & Fault.WATCHDOG
    assert abs(watch.omega_at_off - speed) < 0.05 * speed
    assert_coasted(watch, plant.faults, scenario.plant.true_pars.i_trip)
