"""The controller node on python-can's virtual bus (fast, in-process; the vcan tests cover the real bus)."""

from __future__ import annotations

import dataclasses
import errno
import itertools
import math
import threading
import time

import can
import numpy as np
import pytest

from controllers import ControllerFault
from drivers.protocol import Codec, Command, Fault, Msg, NodeState
from hil.engine.controller_node import ControllerNode
from hil.config.scenario import load_scenario
from hil.engine.sil import run_sil
from hil.engine.loops import FixedPeriodTick, await_first_sensors, run_lockstep
from plant_emulator.node import NodeCfg, PlantNode

SCENARIO = "scenarios/speed-step.toml"
_channels = itertools.count()


@pytest.fixture
def scenario():
    return load_scenario(SCENARIO)


@pytest.fixture
def buses():
    name = f"ctrl-node-test-{next(_channels)}"
    made = [can.Bus(interface="virtual", channel=name) for _ in range(2)]
    yield made
    for bus in made:
        bus.shutdown()


def _short(scenario, duration_s):
    return dataclasses.replace(scenario, run=dataclasses.replace(scenario.run, duration_s=duration_s))


def _lockstep(scenario, buses):
    ctrl_bus, plant_bus = buses
    node = ControllerNode(ctrl_bus, Codec(1), scenario, peer_timeout_s=10.0)
    plant = PlantNode(plant_bus, scenario.plant, NodeCfg(ts_s=scenario.run.ts_s, seed=scenario.run.seed))
    stop = threading.Event()
    thread = threading.Thread(target=run_lockstep, args=(plant, stop.is_set))
    thread.start()
    node.enable()
    try:
        run_lockstep(node, node.stop_event.is_set)
    finally:
        node.shutdown()
        stop.set()
        thread.join(10.0)
    return node, plant


def _sent_voltages(bus, codec):
    out = []
    msg = bus.recv(0)
    while msg is not None:
        if msg.arbitration_id == codec.ids[Msg.VOLTAGE]:
            out.append(codec.decode_voltage(msg.data))
        msg = bus.recv(0)
    return out


def _feed_sensors(bus, codec, seq, omega_m=0.0):
    """SENSORS `seq` as the plant sends it; its CRC becomes the challenge `codec` decodes the answer with."""
    data = codec.encode_sensors(seq, 0.0, 0.0, 0.0, omega_m)
    codec.keep_challenge(data)
    bus.send(can.Message(arbitration_id=codec.ids[Msg.SENSORS], data=data, is_extended_id=False))


def test_lockstep_over_the_bus_matches_offline_within_quantisation(scenario, buses):
    node, plant = _lockstep(scenario, buses)
    bus_report = node.report()
    sil = run_sil(scenario).metrics
    assert bus_report["ticks"] == scenario.run.n_ticks
    assert bus_report["faults"] == []
    # SENSORS carry ω_m at 0.01 rad/s and currents at 0.01 A: errors agree to a few LSB
    assert bus_report["rmse_speed"] == pytest.approx(sil["rmse_speed"], abs=0.02)
    assert bus_report["mean_abs_speed_error"] == pytest.approx(sil["mean_abs_speed_error"], abs=0.02)
    assert bus_report["final_abs_speed_error"] < 0.5
    assert bus_report["max_e1_over_w1"] < 1.0
    assert bus_report["frames"]["controller_rx"]["lost"] == 0
    assert plant.state in (NodeState.STOPPED, NodeState.RUNNING)


def test_stale_sensors_trip_within_three_ticks_and_zero_voltage(scenario, buses):
    ctrl_bus, peer = buses
    codec = Codec(1)
    node = ControllerNode(ctrl_bus, codec, scenario)
    tick = FixedPeriodTick(node)
    node.enable()
    _feed_sensors(peer, codec, 0)
    tick(0, 0.0)
    assert node.state is NodeState.RUNNING
    for k in range(1, 3):
        tick(k, 0.0)
        assert node.state is NodeState.RUNNING
    tick(3, 0.0)
    assert node.state is NodeState.FAULT and node.faults & Fault.WATCHDOG
    assert "3 ticks" in node.report()["faults"][0]
    voltages = _sent_voltages(peer, codec)
    assert voltages[-1][2:] == (0.0, 0.0)


class DownedInterface:
    """Wraps a bus: while `reads_down` / `sends_down`, every recv / send raises ENETDOWN as python-can's
    socketcan bus does on a downed interface. Linux reports the interface going down once per socket, to
    whichever call comes first; when a send takes it, every later send fails and the reads only fall silent."""

    def __init__(self, bus):
        self.bus = bus
        self.reads_down = self.sends_down = False

    def recv(self, timeout=None):
        if self.reads_down:
            raise can.CanOperationError("Failed to receive: Network is down", errno.ENETDOWN)
        return self.bus.recv(timeout)

    def send(self, msg, timeout=None):
        if self.sends_down:
            raise can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN) from OSError(
                errno.ENETDOWN, "Network is down")
        return self.bus.send(msg, timeout)

    def __getattr__(self, name):
        return getattr(self.bus, name)


def _running_over_downable(scenario, buses):
    """A controller node on a DownedInterface over the first of `buses`, enabled and answering its first
    three SENSORS frames from the second: (node, tick, the wrapped bus, the peer bus, the codec)."""
    ctrl_bus, peer = buses
    codec = Codec(1)
    bus = DownedInterface(ctrl_bus)
    node = ControllerNode(bus, codec, scenario)
    tick = FixedPeriodTick(node)
    node.enable()
    for seq in range(3):
        _feed_sensors(peer, codec, seq, omega_m=0.0)
        tick(seq, 0.0)
    assert node.state is NodeState.RUNNING
    return node, tick, bus, peer, codec


def test_a_bus_that_fails_mid_run_latches_bus_and_zero_voltage_follows(scenario, buses):
    node, tick, bus, peer, codec = _running_over_downable(scenario, buses)
    bus.reads_down = True
    for k in range(3, 8):
        assert tick(k, 0.0)  # the node keeps running
    assert node.state is NodeState.FAULT and node.faults == Fault.BUS  # the first fault latched
    report = node.report()
    assert report["frames"]["receive_errors"] == 5
    assert report["faults"][0].endswith("the CAN bus failed: Failed to receive: Network is down [Error Code 100]")
    bus.reads_down = False  # the interface is back: every answer is zero voltage until a CLEAR_FAULT
    _sent_voltages(peer, codec)
    for seq in range(3, 6):
        _feed_sensors(peer, codec, seq)
        tick(seq + 10, 0.0)
    assert [v[2:] for v in _sent_voltages(peer, codec)] == [(0.0, 0.0)] * 3


def test_a_send_that_meets_a_downed_interface_latches_bus(scenario, buses):
    node, tick, bus, peer, codec = _running_over_downable(scenario, buses)
    bus.sends_down = True
    _feed_sensors(peer, codec, 3, omega_m=0.0)
    assert tick(3, 0.0)  # the node keeps running
    assert node.state is NodeState.FAULT and node.faults == Fault.BUS
    report = node.report()
    assert report["frames"]["send_errors"] >= 1 and report["frames"]["receive_errors"] == 0
    assert report["faults"][0].endswith("the CAN bus failed: Failed to transmit: Network is down [Error Code 100]")


def test_a_bus_that_fails_in_lockstep_is_reported_not_raised(scenario, buses):
    ctrl_bus, _ = buses
    bus = DownedInterface(ctrl_bus)
    bus.reads_down = True
    node = ControllerNode(bus, Codec(1), scenario)
    node.enable()
    assert await_first_sensors(node, 0.2) is False
    assert node.faults & Fault.BUS and node.endpoint.rx_errors >= 2


def test_controller_fault_latches_and_only_zero_voltage_follows(scenario, buses, monkeypatch):
    ctrl_bus, peer = buses
    codec = Codec(1)
    node = ControllerNode(ctrl_bus, codec, scenario)
    tick = FixedPeriodTick(node)
    node.enable()

    def broken(*_args):
        raise ControllerFault("u_q", math.nan)

    monkeypatch.setattr(node.task, "step", broken)
    for seq in range(5):
        _feed_sensors(peer, codec, seq)
        tick(seq, 0.0)
    assert node.state is NodeState.FAULT and node.faults & Fault.NONFINITE
    assert all(v[2:] == (0.0, 0.0) for v in _sent_voltages(peer, codec) if v)
    # ENABLE does not leave FAULT; CLEAR_FAULT does, into DISABLED
    node.command({"command": Command.ENABLE})
    assert node.state is NodeState.FAULT
    node.command({"command": Command.CLEAR_FAULT})
    assert node.state is NodeState.DISABLED and node.faults == Fault(0)


def test_disable_set_speed_and_plant_fault(scenario, buses):
    ctrl_bus, peer = buses
    codec = Codec(1)
    node = ControllerNode(ctrl_bus, codec, scenario)
    tick = FixedPeriodTick(node)
    node.enable()
    node.command({"command": Command.SET_SPEED, "omega_m_ref": 42.0})
    _feed_sensors(peer, codec, 0)
    tick(0, 0.0)
    assert node.task.omega_sp == 42.0
    node.command({"command": Command.DISABLE})
    _feed_sensors(peer, codec, 1)
    tick(1, 0.0)
    assert node.state is NodeState.DISABLED
    assert _sent_voltages(peer, codec)[-1][2:] == (0.0, 0.0)
    node.enable()
    peer.send(can.Message(arbitration_id=codec.ids[Msg.HEARTBEAT_PLANT], is_extended_id=False,
                          data=Codec(1).encode(Msg.HEARTBEAT_PLANT, {"state": int(NodeState.FAULT),
                                                                     "faults": int(Fault.OVERCURRENT),
                                                                     "command_counter": 0})))
    tick(2, 0.0)
    assert node.state is NodeState.FAULT and node.faults & Fault.PEER


def test_lockstep_trips_when_the_plant_is_gone(scenario, buses):
    ctrl_bus, _ = buses
    node = ControllerNode(ctrl_bus, Codec(1), _short(scenario, 0.1), plant_alive=lambda: False)
    node.enable()
    run_lockstep(node)
    assert node.state is NodeState.FAULT and node.faults & Fault.PEER
    assert "plant" in node.report()["faults"][0]



class LosesOneFrame:
    """Wraps a bus: the `nth` frame sent with ID `frame_id` is accepted and never delivered (lost on the wire)."""

    def __init__(self, bus, frame_id, nth):
        self.bus, self.frame_id, self.nth, self.seen = bus, frame_id, nth, 0

    def send(self, msg, timeout=None):
        if msg.arbitration_id == self.frame_id:
            self.seen += 1
            if self.seen == self.nth:
                return None
        return self.bus.send(msg, timeout)

    def __getattr__(self, name):
        return getattr(self.bus, name)


@pytest.mark.parametrize("lost", [Msg.SENSORS, Msg.VOLTAGE])
def test_a_frame_lost_in_lockstep_is_sent_again_and_the_run_is_the_lossless_one(scenario, lost):
    """Without the resend the plant waited out the lockstep timeout and tripped WATCHDOG (and the
    controller PEER); now it re-sends SENSORS k once and the trace is bit for bit the lossless run's."""
    scenario = _short(scenario, 0.3)
    codec = Codec(1)
    runs = []
    for nth in (None, 100):
        name = f"ctrl-node-test-{next(_channels)}"
        ctrl_bus, plant_bus = (can.Bus(interface="virtual", channel=name) for _ in range(2))
        if nth is not None and lost is Msg.SENSORS:
            plant_bus = LosesOneFrame(plant_bus, codec.ids[Msg.SENSORS], nth)
        elif nth is not None:
            ctrl_bus = LosesOneFrame(ctrl_bus, codec.ids[Msg.VOLTAGE], nth)
        try:
            runs.append(_lockstep(scenario, (ctrl_bus, plant_bus)))
        finally:
            ctrl_bus.shutdown()
            plant_bus.shutdown()
    (clean, clean_plant), (node, plant) = runs
    assert node.report()["faults"] == [] and plant.faults == Fault(0)
    assert clean_plant.sensors_resent == 0 and plant.sensors_resent == 1
    assert node.rows == clean.rows == scenario.run.n_ticks
    for name in ("u_q", "u_d", "omega_m", "i_q"):
        assert np.array_equal(node.trace.view()[name], clean.trace.view()[name]), name

def test_lockstep_keeps_answering_while_disabled_by_a_host(scenario):
    """DISABLE reaches both nodes; the lockstep plant then re-sends SENSORS until answered, and the
    controller's repeated answer keeps the loop (and its status frames) going until ENABLE."""
    name = f"ctrl-node-test-{next(_channels)}"
    ctrl_bus, plant_bus, host_bus = (can.Bus(interface="virtual", channel=name) for _ in range(3))
    scenario = _short(scenario, 0.6)
    node = ControllerNode(ctrl_bus, Codec(1), scenario, peer_timeout_s=10.0)
    plant = PlantNode(plant_bus, scenario.plant, NodeCfg(ts_s=scenario.run.ts_s, seed=scenario.run.seed))
    stop = threading.Event()
    plant_thread = threading.Thread(target=run_lockstep, args=(plant, stop.is_set))
    ctrl_thread = threading.Thread(target=run_lockstep, args=(node, node.stop_event.is_set))
    host = Codec(1)

    def command(cmd):
        host_bus.send(can.Message(arbitration_id=host.ids[Msg.HOST_COMMAND], is_extended_id=False,
                                  data=host.encode(Msg.HOST_COMMAND, {"command": int(cmd), "controller": 0,
                                                                       "omega_m_ref": 0.0})))

    def wait(predicate, timeout_s=10.0):
        end = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < end:
            time.sleep(0.005)
        return predicate()

    node.enable()
    plant_thread.start()
    ctrl_thread.start()
    try:
        assert wait(lambda: node.rows >= 200)
        command(Command.DISABLE)
        assert wait(lambda: node.state is NodeState.DISABLED)
        ticks = node.periods
        assert wait(lambda: node.periods > ticks + 50), "lockstep stalled while disabled"
        assert node.rows < scenario.run.n_ticks
        command(Command.ENABLE)
        ctrl_thread.join(20.0)
        assert not ctrl_thread.is_alive()
        assert node.rows == scenario.run.n_ticks and node.report()["faults"] == []
    finally:
        node.stop_event.set()
        stop.set()
        ctrl_thread.join(10.0)
        plant_thread.join(10.0)
        for bus in (ctrl_bus, plant_bus, host_bus):
            bus.shutdown()


def test_enable_after_a_cleared_fault_regates_the_plant_at_once_and_nothing_trips(scenario):
    """Controller FAULT (a plant fault it heard) → the plant's inverter goes to its safe state; CLEAR and ENABLE
    at speed: the controller announces RUNNING at once, so the plant modulates its very first answer — no
    period of a controller integrating against a gated-off plant, no over-current when the gates come back."""
    name = f"ctrl-node-test-{next(_channels)}"
    ctrl_bus, plant_bus, host_bus = (can.Bus(interface="virtual", channel=name) for _ in range(3))
    scenario = _short(scenario, 0.9)  # ends before speed-step's load step at 1 s
    node = ControllerNode(ctrl_bus, Codec(1), scenario, peer_timeout_s=10.0)
    plant = PlantNode(plant_bus, scenario.plant, NodeCfg(ts_s=scenario.run.ts_s, seed=scenario.run.seed))
    stop = threading.Event()
    threads = [threading.Thread(target=run_lockstep, args=(plant, stop.is_set)),
               threading.Thread(target=run_lockstep, args=(node, node.stop_event.is_set))]
    host = Codec(1)

    def send(msg, values):
        host_bus.send(can.Message(arbitration_id=host.ids[msg], is_extended_id=False, data=host.encode(msg, values)))

    def command(cmd):
        send(Msg.HOST_COMMAND, {"command": int(cmd), "controller": 0, "omega_m_ref": 0.0})

    def wait(predicate, timeout_s=10.0):
        end = time.monotonic() + timeout_s
        while not predicate() and time.monotonic() < end:
            time.sleep(0.002)
        return predicate()

    node.enable()
    for thread in threads:
        thread.start()
    try:
        assert wait(lambda: node.rows >= 350)  # at the 100-rad/s set-point
        # a plant heartbeat reporting a fault, with a counter the window takes whichever of it and the plant's
        # own next heartbeat comes first (before issue #20 this test sent one per counter value, which now fills
        # the E2E error window)
        host.set_tx_counter(Msg.HEARTBEAT_PLANT, (plant.codec.tx_counter(Msg.HEARTBEAT_PLANT) + 1) % 16)
        send(Msg.HEARTBEAT_PLANT, {"state": int(NodeState.FAULT), "faults": int(Fault.OVERCURRENT), "command_counter": 0})
        assert wait(lambda: node.state is NodeState.FAULT)
        assert wait(lambda: not plant.plant.modulating)  # gates off: the motor coasts
        command(Command.CLEAR_FAULT)
        assert wait(lambda: node.state is NodeState.DISABLED)
        command(Command.ENABLE)
        assert wait(lambda: node.state is NodeState.RUNNING)
        k_enabled = plant.k
        assert wait(lambda: plant.k > k_enabled + 2)
        assert plant.controller_running and plant.plant.modulating
        threads[1].join(30.0)
        assert not threads[1].is_alive()
    finally:
        node.stop_event.set()
        stop.set()
        for thread in threads:
            thread.join(10.0)
        for bus in (ctrl_bus, plant_bus, host_bus):
            bus.shutdown()
    assert plant.faults == Fault(0) and plant.plant.tripped == "", plant.transitions
    assert [f for f in node.report()["faults"] if "plant" not in f] == []


def test_realtime_plant_death_trips_within_three_ticks_and_ends_the_run(scenario, buses):
    ctrl_bus, peer = buses
    codec = Codec(1)
    alive = [True]
    node = ControllerNode(ctrl_bus, codec, scenario, plant_alive=lambda: alive[0])
    tick = FixedPeriodTick(node)
    node.enable()
    _feed_sensors(peer, codec, 0)
    assert tick(0, 0.0)
    alive[0] = False
    results = [tick(k, 0.0) for k in (1, 2, 3)]
    assert results == [True, True, False]
    assert node.state is NodeState.FAULT and node.faults & Fault.WATCHDOG and node.plant_gone
