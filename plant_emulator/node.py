"""The plant emulator as a node on the CAN bus: PMSM model, inverter, sensors and load behind SENSORS/VOLTAGE.

One control period k (t_k = k·T) in either mode, the timing of hil/engine/sil.py and of a real drive:

    y_k = sensors(x(t_k))                           → SENSORS (seq = k mod 16)
    VOLTAGE (seq_echo = k mod 16) ←                 the controller's answer, u_k
    x over [t_k, t_k+1] with u_{k−1} held (ZOH)     one period of computational delay
    u_k becomes the applied voltage for the next period

- Lockstep (`hil.engine.plant_loops.run_lockstep`): send SENSORS k, wait for VOLTAGE k, advance exactly one period. Only the
  bus traffic paces the run, so two runs fed the same voltages give bit-identical trajectories.
- Real time (`run_realtime`): `hil.clock.scheduler.FixedPeriodScheduler` ticks every T/plant_period_divider;
  each tick takes the newest valid VOLTAGE (applied from this plant period on), sends SENSORS on
  control-period boundaries and integrates one plant period. Deadlines the scheduler skipped are
  integrated afterwards with the voltage held, so simulated time stays wall time.

`PlantNode` itself does not know the mode: the two runners call the same primitives.

State machine (NodeState of the DBC; every state but RUNNING applies 0 V):

    INIT ──valid VOLTAGE──▶ RUNNING ──watchdog / |i_dq| > i_trip / |ω_m| > ω_trip / non-finite──▶ FAULT
      ▲                       │ DISABLE                                                          │
      │                       ▼                                                                  │
      └──ENABLE/CLEAR_FAULT── DISABLED ◀───────────── (FAULT is latched) ──ENABLE/CLEAR_FAULT────┘  (both to INIT)

Watchdog: RUNNING and no valid VOLTAGE for `watchdog_periods` control periods (real time: counted in
plant ticks actually executed, so a stall of this process alone is an overrun, not a trip; lockstep:
a wall-clock `lockstep_timeout_s` while waiting for VOLTAGE k) → FAULT with Fault.WATCHDOG, 0 V.

Received frames go through `drivers.protocol.Receiver` (unknown ID, DLC, CRC, decode, range, rolling
counter); a decoded VOLTAGE is then checked here: its seq_echo must answer one of the last
`watchdog_periods` SENSORS frames (lockstep: exactly the last one) and be newer than the last accepted
one ("seq"), and |u_αβ| must not exceed u_dc ("range": no inverter command is that large; commands
between u_dc/√3 and u_dc are limited by the inverter, as physics would). Every rejected frame counts
once, per kind, in `counters` and in PLANT_STATUS; none is ever applied.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can

from drivers.protocol import Codec, Command, Fault, FrameError, Msg, NodeState, Receiver
from plant_emulator.config import PlantConfig
from plant_emulator.inverter import Inverter
from plant_emulator.model import PmsmModel
from plant_emulator.sensors import SensorModel

#: frames the plant consumes (kernel receive filters are installed for exactly these)
CONSUMES = (Msg.VOLTAGE, Msg.HOST_COMMAND, Msg.HEARTBEAT_CTRL)
#: seq_echo and SENSORS seq are 4-bit: an answer is identified modulo 16
SEQ_MODULO = 16
#: longest a lockstep wait blocks in one recv, so heartbeats keep flowing and a stop is seen
_POLL_S = 0.01
#: lockstep, before any controller answered: repeat SENSORS k this often
HANDSHAKE_RESEND_S = 0.05
#: hil/engine/sil.py draws its frame losses from Random(seed + this); the plant uses the same stream
FRAME_LOSS_SEED_OFFSET = 7919

_TRIP_FAULT = {"over_current": Fault.OVERCURRENT, "over_speed": Fault.OVERSPEED, "non_finite": Fault.NONFINITE}
_ZERO_VOLTAGE_STATES = (NodeState.INIT, NodeState.DISABLED, NodeState.FAULT, NodeState.STOPPED)


@dataclass(frozen=True)
class NodeCfg:
    """Bus-side settings of the plant node (the machine itself is a PlantConfig).

    ts_s: control period T [s]; plant_period_divider: plant ticks per control period (real time);
    watchdog_periods: control periods without a valid VOLTAGE before the watchdog trips;
    lockstep_timeout_s: wall-clock wait for VOLTAGE k in lockstep before the same trip;
    duration_s: simulated time to run (None: until stopped); frame_loss: probability that a
    valid VOLTAGE is dropped, drawn twice per frame like hil/engine/sil.py (one draw per direction);
    seed: the scenario seed (sensor noise, frame loss).
    """

    ts_s: float = 1e-3
    node_id: int = 1
    plant_period_divider: int = 1
    watchdog_periods: int = 3
    lockstep_timeout_s: float = 0.5
    duration_s: float | None = None
    frame_loss: float = 0.0
    seed: int = 1

    def __post_init__(self) -> None:
        checks = {
            "ts_s": math.isfinite(self.ts_s) and self.ts_s > 0.0,
            "plant_period_divider": isinstance(self.plant_period_divider, int) and self.plant_period_divider >= 1,
            "watchdog_periods": isinstance(self.watchdog_periods, int) and self.watchdog_periods >= 1,
            "lockstep_timeout_s": math.isfinite(self.lockstep_timeout_s) and self.lockstep_timeout_s > 0.0,
            "duration_s": self.duration_s is None or (math.isfinite(self.duration_s) and self.duration_s > 0.0),
            "frame_loss": 0.0 <= self.frame_loss < 1.0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"NodeCfg.{name}: invalid value {getattr(self, name)!r}")

    @property
    def plant_period_s(self) -> float:
        return self.ts_s / self.plant_period_divider

    @property
    def n_periods(self) -> int | None:
        """Control periods to run, or None for an open-ended run."""
        return None if self.duration_s is None else int(round(self.duration_s / self.ts_s))


#: a per-plant-period observer: hook(node, t_s, tau_load), called before the step over [t_s, t_s + dt]
StepHook = Callable[["PlantNode", float, float], None]


class PlantNode:
    """The emulated drive on the bus; the loops of hil.engine.plant_loops drive it.

    Attributes read by hooks and tests: `model` (true state), `state`, `faults`, `u_alpha`/`u_beta`
    (the voltage applied over the current plant period, after the inverter), `tau_load`, `k` (next
    control period to sample), `counters` (per-kind frame counts), `pars` (true machine data).
    """

    def __init__(self, bus: can.BusABC, plant: PlantConfig, cfg: NodeCfg, hooks: Sequence[StepHook] = (),
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.bus = bus
        self.plant = plant
        self.cfg = cfg
        self.hooks = tuple(hooks)
        self.clock = clock
        self.codec = Codec(cfg.node_id)
        self.receiver = Receiver(self.codec, CONSUMES)
        self.counters = self.receiver.counters
        self.pars = plant.true_pars
        self.model = PmsmModel(self.pars, substeps=plant.substeps)
        self.model.reset(omega_m=plant.omega_m_initial, theta_e=plant.theta_e_initial)
        self.sensors = SensorModel(plant.sensors, seed=cfg.seed)
        self.inverter = Inverter(self.pars.u_dc, plant.inverter_limit)
        self.load = plant.load
        self._loss_rng = random.Random(cfg.seed + FRAME_LOSS_SEED_OFFSET)
        self._ids = self.codec.ids
        self._id_sensors = self._ids[Msg.SENSORS]
        self._sensor_bounds = tuple(self.codec.signal_range(Msg.SENSORS, n) for n in ("i_a", "i_b", "omega_m"))
        self._tau_load_bounds = self.codec.signal_range(Msg.PLANT_STATUS, "tau_load")
        self._status_period_s = self.codec.cycle_time_s(Msg.PLANT_STATUS)
        self._heartbeat_period_s = self.codec.cycle_time_s(Msg.HEARTBEAT_PLANT)
        self._status_pages = _page_count(self.codec, Msg.PLANT_STATUS)
        self._max_age = 0
        self._n_periods = cfg.n_periods  # read several times per tick; cfg is frozen
        self._drift = plant.drift_applier()
        self.state = self.state_at_stop = NodeState.INIT
        self.faults = Fault(0)
        self.u_alpha = 0.0
        self.u_beta = 0.0
        self.tau_load = 0.0
        self.k = 0
        self.frames_lost_injected = 0
        self.tx_errors = 0
        self.rx_errors = 0  # reads the bus refused (e.g. ENETDOWN: the interface went down)
        self.bus_errors = 0
        self.overruns = 0
        self.voltages_accepted = 0
        self._last_measurement = (0.0, 0.0, 0.0, 0.0)
        self._k_sent = -1
        self._k_accepted = -1
        self._u_new = (0.0, 0.0)
        self._next_status = 0.0
        self._next_heartbeat = 0.0
        self._status_page = 0
        self.transitions: list[tuple[float, NodeState, Fault]] = []

    # ---- receiving --------------------------------------------------------------------------

    def receive(self, timeout_s: float) -> bool:
        """Handle frames arriving within `timeout_s` (0: only those already queued); True once a
        valid VOLTAGE was accepted (it stops there, the rest stay queued)."""
        bus = self.bus
        try:
            msg = bus.recv(timeout_s)
            while msg is not None:
                if self.handle(msg):
                    return True
                msg = bus.recv(0.0)
        except can.CanError:
            self._bus_failed(timeout_s)
        return False

    def _bus_failed(self, timeout_s: float) -> None:
        """The bus refused a read (interface down, bus-off): latch BUS (zero voltage) and keep going."""
        self.rx_errors += 1
        if self.state is not NodeState.STOPPED:
            self.trip(Fault.BUS)
        time.sleep(timeout_s)  # a downed interface fails at once: keep the caller's pace

    def handle(self, frame: can.Message) -> bool:
        """Classify one received frame; True if it was a valid VOLTAGE now pending for the next period."""
        if frame.is_error_frame:
            self.bus_errors += 1
            return False
        if frame.is_remote_frame or frame.is_extended_id:
            self.counters.count("unknown_id")
            return False
        result = self.receiver.receive(frame.arbitration_id, frame.data)
        if result is None:
            return False
        msg, values = result
        if msg is Msg.VOLTAGE:
            return self._take_voltage(values)
        if msg is Msg.HOST_COMMAND:
            self._command(values["command"])
        return False

    def _take_voltage(self, values: tuple) -> bool:
        seq_echo, _, u_alpha, u_beta = values
        age = (self._k_sent - seq_echo) % SEQ_MODULO
        k_echo = self._k_sent - age
        if age > self._max_age or k_echo <= self._k_accepted:
            self._reclassify("seq")
            return False
        if math.hypot(u_alpha, u_beta) > self.pars.u_dc:
            self._reclassify("range")
            return False
        self._k_accepted = k_echo
        p = self.cfg.frame_loss
        if p and (self._loss_rng.random() < p or self._loss_rng.random() < p):
            self.frames_lost_injected += 1
            self.counters.lost += 1
            return True
        self.voltages_accepted += 1
        if self.state is NodeState.INIT:
            self._set_state(NodeState.RUNNING)
        if self.state is NodeState.RUNNING:
            self._u_new = (u_alpha, u_beta)
        return True

    def _reclassify(self, kind: str) -> None:
        """A frame the Receiver passed as ok is rejected by the node: move its count to `kind`."""
        self.counters.ok -= 1
        self.counters.count(kind)

    def _command(self, command: int) -> None:
        if command in (Command.ENABLE, Command.CLEAR_FAULT):
            if self.state in (NodeState.FAULT, NodeState.DISABLED):
                self.faults = Fault(0)
                self._set_state(NodeState.INIT)
        elif command == Command.DISABLE and self.state in (NodeState.INIT, NodeState.RUNNING):
            self._set_state(NodeState.DISABLED)

    # ---- state ------------------------------------------------------------------------------

    def _set_state(self, state: NodeState) -> None:
        self.state = state
        if state in _ZERO_VOLTAGE_STATES:
            self._u_new = (0.0, 0.0)
            self.u_alpha = self.u_beta = 0.0
        self.transitions.append((self.model.t, state, self.faults))

    def trip(self, fault: Fault) -> None:
        """Latch FAULT with `fault` added to the fault bits; the applied voltage is 0 from now on."""
        self.faults |= fault
        if self.state not in (NodeState.FAULT, NodeState.STOPPED):
            self._set_state(NodeState.FAULT)

    def watchdog_expired(self) -> None:
        """No valid VOLTAGE in time: trips when RUNNING (INIT/DISABLED wait for a controller)."""
        if self.state is NodeState.RUNNING:
            self.trip(Fault.WATCHDOG)

    def stop(self) -> None:
        """Zero voltage, STOPPED, and every status page (final counters) and a heartbeat on the bus."""
        self.state_at_stop = self.state
        self._set_state(NodeState.STOPPED)
        for page in range(self._status_pages):
            self._status_page = page
            self._send_status()
        self._status_page = 0
        self._send_heartbeat()

    # ---- one period ---------------------------------------------------------------------------

    def latch_voltage(self) -> None:
        """The newest valid voltage becomes the applied one for the next plant period (via the inverter)."""
        if self.state is NodeState.RUNNING:
            self.u_alpha, self.u_beta = self.inverter.apply(*self._u_new)

    def sample_and_send(self) -> None:
        """Measure the machine at t_k and send SENSORS k (sensor full scale = the wire range)."""
        i_a, i_b, theta_e, omega_m = self.sensors.measure(self.model)
        (lo_i, hi_i), (lo_b, hi_b), (lo_w, hi_w) = self._sensor_bounds
        self._last_measurement = (min(max(i_a, lo_i), hi_i), min(max(i_b, lo_b), hi_b), theta_e,
                                  min(max(omega_m, lo_w), hi_w))
        self._k_sent = self.k
        self.resend_sensors()

    def resend_sensors(self) -> None:
        """(Re)send the last measurement as SENSORS k (lockstep hand-shake before a controller answers)."""
        try:
            data = self.codec.encode_sensors(self.k, *self._last_measurement)
        except FrameError:
            self.trip(Fault.NONFINITE)
            return
        self._send(self._id_sensors, data)

    def integrate(self, dt: float) -> None:
        """Advance the machine over [t, t + dt] with the applied voltage and the load torque held."""
        model = self.model
        t = model.t
        if self._drift is not None:
            self._drift.apply(model, t)
        self.tau_load = tau_load = self.load.torque(t, model.omega_m)
        for hook in self.hooks:
            hook(self, t, tau_load)
        model.step(self.u_alpha, self.u_beta, tau_load, dt)
        reason = model.trip()
        if reason:
            self.trip(_TRIP_FAULT[reason])
            if reason == "non_finite":
                model.reset(theta_e=0.0, t=model.t)

    @property
    def finished(self) -> bool:
        n = self._n_periods
        return n is not None and self.k >= n

    # ---- slow frames --------------------------------------------------------------------------

    def service(self, now: float) -> None:
        """Send PLANT_STATUS (one page per DBC cycle time, round robin) and HEARTBEAT_PLANT when due."""
        if now >= self._next_status:
            self._next_status = now + self._status_period_s
            self._send_status()
            self._status_page = (self._status_page + 1) % self._status_pages
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + self._heartbeat_period_s
            self._send_heartbeat()

    def status_values(self) -> dict[str, float]:
        """Every PLANT_STATUS signal (all pages) as it would be sent now."""
        values = self.counters.status_signals()
        tau_load = self.tau_load
        lo, hi = self._tau_load_bounds
        values.update(state=int(self.state), faults=int(self.faults), u_dc=self.pars.u_dc,
                      tau_load=min(max(tau_load, lo), hi) if math.isfinite(tau_load) else 0.0)
        return values

    def _send_status(self) -> None:
        try:
            data = self.codec.encode_page(Msg.PLANT_STATUS, self._status_page, self.status_values())
        except FrameError:
            self.tx_errors += 1
            return
        self._send(self._ids[Msg.PLANT_STATUS], data)

    def _send_heartbeat(self) -> None:
        data = self.codec.encode(Msg.HEARTBEAT_PLANT, {"state": int(self.state), "faults": int(self.faults)})
        self._send(self._ids[Msg.HEARTBEAT_PLANT], data)

    def _send(self, arbitration_id: int, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))
        except can.CanError:
            self.tx_errors += 1

    def set_answer_window(self, max_age: int) -> None:
        """VOLTAGE may answer SENSORS k−max_age..k (the runner's choice: lockstep 0, real time
        watchdog_periods − 1; at most 7 so that an answer is unambiguous modulo 16)."""
        self._max_age = max(0, min(max_age, SEQ_MODULO // 2 - 1))


def _page_count(codec: Codec, msg: Msg) -> int:
    page = codec.message(msg).get_signal_by_name("page")
    return int(page.maximum) + 1
