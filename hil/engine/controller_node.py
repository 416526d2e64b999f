"""The controller node: the bench daemon's control loop on the bus.

Each control tick it takes the newest valid SENSORS frame, runs the scenario's ControlTask
(Clarke → Park → backstepping or cascaded PI → inverse Park → voltage limit) and answers with a
VOLTAGE frame echoing the SENSORS sequence number.  Two ways to drive it, same object:

- real time: `run_realtime` ticks on a FixedPeriodScheduler; a tick without a fresh SENSORS frame
  sends nothing (the plant holds its last voltage), `stale_ticks` of them in a row trip the node;
- lockstep: `run_lockstep` answers each SENSORS k with VOLTAGE k as soon as it arrives.

State machine (NodeState of the DBC): DISABLED ──ENABLE──▶ RUNNING ──DISABLE──▶ DISABLED;
any fault ──▶ FAULT (latched, zero voltage on every answer) ──CLEAR_FAULT──▶ DISABLED.
Faults: no fresh SENSORS for `stale_ticks` ticks (WATCHDOG), a non-finite or out-of-range value in
the controller or on its way to the bus (NONFINITE / RANGE), plant fault bits or a dead plant (PEER).
Stale ticks are counted from the first SENSORS frame on.  Injected frame loss ([faults] frame_loss)
is the plant node's job, for both directions, as in hil/engine/sil.py.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import can

from controllers import ControllerFault
from drivers.bus import BusMonitor
from drivers.busload import DEFAULT_BITRATE, frame_bits_worst_case
from drivers.e2e import COUNTER_MODULO
from drivers.protocol import Codec, Command, ControllerKind, Fault, Msg, NodeState, Receiver
from hil.engine.control_task import ControlTask
from hil.config.scenario import Scenario
from hil.results.trace import TraceBuffer, scenario_metrics

CONSUMES = (Msg.SENSORS, Msg.HOST_COMMAND, Msg.PLANT_STATUS, Msg.HEARTBEAT_PLANT)
CONTROLLER_OF_KIND = {ControllerKind.BACKSTEPPING: "backstepping", ControllerKind.CASCADE_PI: "cascade-pi"}
KIND_OF_CONTROLLER = {name: kind for kind, name in CONTROLLER_OF_KIND.items()}
#: worst-case stuffed bits of a classic 11-bit frame by DLC (bus-load accounting, one lookup per frame)
FRAME_BITS = tuple(frame_bits_worst_case(dlc) for dlc in range(9))
CTRL_STATUS_PAGES = 5
#: ticks between updates of the loop statistics and the bus-load estimate
LOAD_WINDOW_TICKS = 64

FAULT_TEXT = {
    Fault.WATCHDOG: "no fresh SENSORS frame for {stale} ticks",
    Fault.NONFINITE: "non-finite value inside the controller",
    Fault.RANGE: "voltage outside the wire range",
    Fault.PEER: "plant fault or plant gone",
    Fault.BUS: "the CAN bus failed: {error}",
}


class ControllerNode:
    """One controller on one bus; `bus` is any python-can bus, `codec` a drivers.protocol.Codec."""

    def __init__(
        self,
        bus: can.BusABC,
        codec: Codec,
        scenario: Scenario,
        *,
        controller: str | None = None,
        stale_ticks: int = 3,
        stop_on_fault: bool = False,
        forever: bool = False,
        plant_alive: Callable[[], bool] | None = None,
        recorder=None,
    ) -> None:
        self.bus = bus
        self.codec = codec
        self._ids = codec.ids
        self._lateness_max_s = codec.signal_range(Msg.CTRL_STATUS, "worst_lateness")[1]
        self._setpoint_range = codec.signal_range(Msg.CTRL_STATUS, "omega_m_ref")
        self.scenario = scenario
        self.task = ControlTask(scenario, controller)
        self.ts_s = scenario.run.ts_s
        self.stale_ticks = stale_ticks
        self.stop_on_fault = stop_on_fault
        self.forever = forever
        #: where the plant is a process or thread this node can see, whether it still runs
        self.plant_alive = plant_alive or (lambda: True)
        self.plant_gone = False
        self.receiver = Receiver(codec, CONSUMES)
        self._rx = self.receiver.counters
        self.trace = TraceBuffer(scenario.run.n_ticks)
        self.recorder = recorder
        self.state = NodeState.DISABLED
        self.faults = Fault(0)
        self.fault_log: list[str] = []
        self.send_errors = 0  # frames this node could not send
        self.receive_errors = 0  # reads the bus refused (e.g. ENETDOWN: the interface went down)
        self.monitor = BusMonitor(bus)  # error frames, bus state, frames that are not ours
        self.frames_tx = 0
        self._bits_seen = 0
        self._load_window = (time.perf_counter(), 0)
        self.bus_load = 0.0
        self.plant_state: int | None = None
        self.plant_rx: dict[str, int] = {}
        # newest SENSORS: (seq, i_a, i_b, theta_e, omega_m)
        self._sensors: tuple | None = None
        self._sensors_raw = bytearray()
        self._last_u_alpha = self._last_u_beta = 0.0
        self._fresh = False
        self._stale = 0
        self._k = -1
        self._k0: int | None = None
        self._row_t: float | None = None
        self._row_values: tuple = ()
        self._tick_count = 0
        self._status_every = max(1, round(codec.cycle_time_s(Msg.CTRL_STATUS) / self.ts_s))
        self._heartbeat_every = max(1, round(codec.cycle_time_s(Msg.HEARTBEAT_CTRL) / self.ts_s))
        self._page = 0
        self.deadline_misses = 0
        self.worst_lateness_s = 0.0
        #: hil.clock.loopstats.LoopSummary of the last real-time run (None in lockstep)
        self.timing = None
        self.stop_event = threading.Event()

    # -- receive -------------------------------------------------------------------------------

    def handle(self, msg: can.Message) -> None:
        """Classify one received frame and act on it; never raises for bad input."""
        if not self.monitor.observe(msg):
            return
        self._bits_seen += FRAME_BITS[len(msg.data)]
        got = self.receiver.receive(msg.arbitration_id, msg.data)
        if got is None:
            return
        kind, values = got
        if kind is Msg.SENSORS:
            self._sensors = values
            self._sensors_raw = msg.data
            self._fresh = True
        elif kind is Msg.HOST_COMMAND:
            self.command(values)
        elif kind is Msg.PLANT_STATUS:
            self._plant_status(values)
        else:
            self._plant_state(int(values["state"]), int(values["faults"]))

    def _plant_status(self, values: dict) -> None:
        page = int(values["page"])
        if page == 0:
            self._plant_state(int(values["state"]), int(values["faults"]))
        else:
            self.plant_rx.update({k: int(v) for k, v in values.items() if k.startswith("rx_")})

    def _plant_state(self, state: int, faults: int) -> None:
        self.plant_state = state
        if faults and self.state is NodeState.RUNNING:
            self.trip(Fault.PEER, f"plant reports faults {Fault(faults & 0xFFF)!r} (state {NodeState(state).name})")

    def drain(self) -> None:
        """Handle every frame already queued, without blocking."""
        recv = self.bus.recv
        try:
            msg = recv(0.0)
            while msg is not None:
                self.handle(msg)
                msg = recv(0.0)
        except can.CanError as exc:
            self._bus_failed(exc)

    def _recv(self, timeout_s: float) -> can.Message | None:
        """bus.recv(timeout_s); a bus that refuses to be read answers None after the timeout (see _bus_failed)."""
        try:
            return self.bus.recv(timeout_s)
        except can.CanError as exc:
            self._bus_failed(exc)
            time.sleep(timeout_s)  # a downed interface fails at once: keep the caller's pace
            return None

    def _bus_failed(self, exc: can.CanError) -> None:
        """The bus refused a read (interface down, bus-off): latch BUS and keep going, answering zero
        voltage once frames flow again; in lockstep a plant that stays silent still ends the run."""
        self.receive_errors += 1
        self.trip(Fault.BUS, FAULT_TEXT[Fault.BUS].format(error=exc))

    # -- host commands ---------------------------------------------------------------------------

    def command(self, values: dict) -> None:
        """Apply a HOST_COMMAND (already validated by the codec)."""
        cmd = int(values["command"])
        if cmd == Command.ENABLE:
            self.enable()
        elif cmd == Command.DISABLE:
            if self.state is NodeState.RUNNING:
                self.state = NodeState.DISABLED
                self._event("DISABLED by host command")
        elif cmd == Command.CLEAR_FAULT:
            self.clear()
        elif cmd == Command.SET_SPEED:
            self.task.override_setpoint = float(values["omega_m_ref"])
            self._event(f"speed set-point {self.task.override_setpoint:g} rad/s by host command")
        elif cmd == Command.SELECT_CONTROLLER and self.state is not NodeState.RUNNING:
            name = CONTROLLER_OF_KIND[ControllerKind(int(values["controller"]))]
            if name != self.task.controller_name:
                override = self.task.override_setpoint
                self.task = ControlTask(self.scenario, name)
                self.task.override_setpoint = override

    def enable(self) -> None:
        if self.state is NodeState.DISABLED:
            self.task.reset()
            self.state = NodeState.RUNNING
            self._event(f"RUNNING ({self.task.controller_name})")

    def clear(self) -> None:
        if self.state is NodeState.FAULT:
            self.faults = Fault(0)
            self._stale = 0
            self.state = NodeState.DISABLED
            self._event("fault cleared: DISABLED")

    def _bench_time(self) -> float:
        return (self._k - self._k0) * self.ts_s if self._k0 is not None else 0.0

    def _event(self, text: str, level: str = "INFO") -> None:
        """A state change as a telemetry text event (rare: never per tick)."""
        if self.recorder is not None:
            self.recorder.event(self._bench_time(), text, level)

    def trip(self, fault: Fault, reason: str) -> None:
        """Latch FAULT with `reason`; from now on every answer is zero voltage.

        Each fault bit is logged (report `faults`, a text event) the first time it is set, also
        when the node is already in FAULT for another reason.
        """
        new = fault & ~self.faults
        self.faults |= fault
        self.state = NodeState.FAULT
        if new:
            self.fault_log.append(f"t={self._bench_time():.4f} s: {reason}")
            self._event(f"FAULT: {reason}", "ERROR")

    # -- control -------------------------------------------------------------------------------

    def control_step(self) -> None:
        """Answer the newest SENSORS frame: compute (when RUNNING) and send VOLTAGE."""
        seq, i_a, i_b, theta_e, omega_m = self._sensors
        self._row_t = None
        self._fresh = False
        self._stale = 0
        if self._k < 0:
            self._k = seq
        else:
            self._k += (seq - self._k) % COUNTER_MODULO or COUNTER_MODULO
        u_alpha = u_beta = 0.0
        if self.state is NodeState.RUNNING:
            if self._k0 is None:
                self._k0 = self._k
            row = self._k - self._k0
            t = row * self.ts_s
            try:
                u_alpha, u_beta = self.task.step(t, i_a, i_b, theta_e, omega_m)
            except (ControllerFault, ArithmeticError, ValueError) as exc:
                self.trip(Fault.NONFINITE, str(exc))
                u_alpha = u_beta = 0.0
            else:
                self._row_values = self.task.signals.snapshot()
                self.trace.record(row, t, self._row_values)
                self._row_t = t
        self.send_voltage(seq, u_alpha, u_beta)

    def send_voltage(self, seq: int, u_alpha: float, u_beta: float) -> None:
        """Encode and send; a value the wire cannot carry trips RANGE and sends zero instead."""
        try:
            data = self.codec.encode_voltage(seq, u_alpha, u_beta)
        except Exception as exc:  # FrameError (nan/range) or anything else: never put it on the bus
            self.trip(Fault.RANGE, f"VOLTAGE not encodable ({exc}); sent zero instead")
            data = self.codec.encode_voltage(seq, 0.0, 0.0)
            u_alpha = u_beta = 0.0
        self._last_u_alpha = u_alpha
        self._last_u_beta = u_beta
        self._send(Msg.VOLTAGE, data)

    def _send(self, msg: Msg, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=self._ids[msg], data=data, is_extended_id=False), timeout=0.01)
        except can.CanError:
            self.send_errors += 1
            return
        self.frames_tx += 1
        self._bits_seen += FRAME_BITS[len(data)]

    def _telemetry(self, lateness_s: float, t_wake: float) -> None:
        """One telemetry row for the tick just answered (controller signals, loop timing, bus counters)."""
        if self.recorder is None or self._row_t is None:
            return
        rx = self._rx
        self.recorder.record_controller(
            self._row_t, self._row_values, (lateness_s, time.perf_counter() - t_wake, self.deadline_misses),
            (self.frames_tx, rx.ok + rx.rejected, rx.crc + rx.counter, rx.lost + self.send_errors, self.bus_load))

    def _update_bus_load(self, window_s: float | None = None) -> None:
        """Busy fraction of a DEFAULT_BITRATE bus over the last window (worst-case stuffed bits of the frames
        seen): per wall second in real time, per simulated second (`window_s`) in lockstep."""
        t0, bits0 = self._load_window
        now = time.perf_counter()
        elapsed = window_s if window_s is not None else now - t0
        if elapsed > 0:
            self.bus_load = (self._bits_seen - bits0) / DEFAULT_BITRATE / elapsed
        self._load_window = (now, self._bits_seen)

    def send_slow_frames(self) -> None:
        """CTRL_STATUS (one page per call, round robin) and HEARTBEAT_CTRL at their DBC rates."""
        n = self._tick_count
        self._tick_count += 1
        if n % self._status_every == 0:
            self._send(Msg.CTRL_STATUS, self.codec.encode_page(Msg.CTRL_STATUS, self._page, self.status_values()))
            self._page = (self._page + 1) % CTRL_STATUS_PAGES
        if n % self._heartbeat_every == 0:
            self.send_heartbeat()

    def send_heartbeat(self) -> None:
        self._send(Msg.HEARTBEAT_CTRL, self.codec.encode(Msg.HEARTBEAT_CTRL,
                                                          {"state": int(self.state), "faults": int(self.faults)}))

    def status_values(self) -> dict:
        setpoint = self.task.override_setpoint
        if setpoint is None:
            setpoint = self.task.omega_sp
        return {
            "state": int(self.state),
            "faults": int(self.faults),
            "deadline_misses": min(self.deadline_misses, 0xFFFF),
            "worst_lateness": min(self.worst_lateness_s, self._lateness_max_s),
            **self.receiver.counters.status_signals(),
            "controller": int(KIND_OF_CONTROLLER[self.task.controller_name]),
            "omega_m_ref": min(max(setpoint, self._setpoint_range[0]), self._setpoint_range[1]),
        }

    # -- loops ---------------------------------------------------------------------------------

    @property
    def rows(self) -> int:
        return self.trace.rows

    def done(self) -> bool:
        """The run is over: trace full (unless `forever`: a daemon records the first duration only and
        keeps running), stop requested, the plant stopped, or tripped with `stop_on_fault`."""
        return ((not self.forever and self.trace.rows >= self.trace.capacity) or self.stop_event.is_set()
                or self.plant_state == NodeState.STOPPED or self.plant_gone
                or (self.stop_on_fault and self.state is NodeState.FAULT))

    def realtime_tick(self, k: int, t_due_s: float) -> bool:
        """One scheduler tick: drain, answer fresh SENSORS or count a stale tick."""
        t_wake = time.perf_counter()
        self.drain()
        if self._fresh:
            self.control_step()
            self._telemetry(t_wake - t_due_s, t_wake)
        elif self._sensors is not None:
            self._stale += 1
            if self._stale >= self.stale_ticks and self.state is NodeState.RUNNING:
                self.trip(Fault.WATCHDOG, FAULT_TEXT[Fault.WATCHDOG].format(stale=self._stale))
                if self._sensors is not None:
                    self.send_voltage(self._sensors[0], 0.0, 0.0)
            if self._stale >= self.stale_ticks and not self.plant_alive():
                self._plant_gone()
        self.send_slow_frames()
        return not self.done()

    def run_realtime(self, scheduler, *, max_ticks: int | None = None,
                     before_tick: Callable[[int], None] | None = None) -> None:
        """Tick on `scheduler` (hil.clock.scheduler.FixedPeriodScheduler) until the trace is full or stopped.

        `before_tick(k)` runs first in each tick (the embedded plant's periods, see hil.commands.up).
        """
        stats = scheduler.stats

        def tick(k: int, t_due_s: float) -> bool:
            if before_tick is not None:
                before_tick(k)
            keep_going = self.realtime_tick(k, t_due_s)
            if k % LOAD_WINDOW_TICKS == 0:
                snap = stats.snapshot()
                self.deadline_misses = snap.deadline_misses
                self.worst_lateness_s = snap.lateness_max_s
                self._update_bus_load()
            return keep_going

        self.timing = scheduler.run(tick, n_ticks=max_ticks, stop=self.stop_event)

    def await_first_sensors(self, timeout_s: float) -> bool:
        """Read frames until the plant's first SENSORS frame is in (True; also when stopped meanwhile);
        False when `timeout_s` passes or the plant is gone first. The frame is answered by the run loop."""
        deadline = time.monotonic() + timeout_s
        while self._sensors is None:
            if self.stop_event.is_set():
                return True
            if time.monotonic() > deadline or not self.plant_alive():
                return False
            msg = self._recv(0.05)
            if msg is not None:
                self.handle(msg)
        return True

    def collect_status(self, seconds: float) -> None:
        """After a run: keep reading PLANT_STATUS for `seconds`, so the plant's final counters are in the report."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self._recv(0.01)
            if msg is None or msg.is_error_frame:
                continue
            got = self.receiver.receive(msg.arbitration_id, msg.data)
            if got is not None and got[0] is Msg.PLANT_STATUS:
                self._plant_status(got[1])

    def _plant_gone(self) -> None:
        self.trip(Fault.PEER, "plant process gone")
        self.plant_gone = True

    def run_lockstep(self, *, timeout_s: float = 5.0) -> None:
        """Answer each SENSORS frame at once until the trace is full, stopped, or the plant is gone.

        The plant is declared gone when `plant_alive()` turns False (checked every 3 periods of
        silence) or nothing arrives for `timeout_s` of wall time.
        """
        slice_s = 3.0 * self.ts_s
        silent_since = time.monotonic()
        if self._fresh:  # a SENSORS frame read before the loop (await_first_sensors)
            self._lockstep_answer(time.perf_counter())
        while not self.done():
            msg = self._recv(slice_s)
            if msg is None:
                now = time.monotonic()
                if not self.plant_alive():
                    self._plant_gone()
                    return
                if now - silent_since > timeout_s:
                    self.trip(Fault.PEER, f"plant silent for {timeout_s} s")
                    return
                continue
            silent_since = time.monotonic()
            t_wake = time.perf_counter()
            self.handle(msg)
            if not self._fresh and self._is_resend(msg):
                self.send_voltage(self._sensors[0], self._last_u_alpha, self._last_u_beta)
            if self._fresh:
                self._lockstep_answer(t_wake)

    def _lockstep_answer(self, t_wake: float) -> None:
        """Answer the fresh SENSORS frame, record the tick, send the slow frames due."""
        self.control_step()
        self._telemetry(0.0, t_wake)
        self.send_slow_frames()
        if self._tick_count % LOAD_WINDOW_TICKS == 0:
            self._update_bus_load(LOAD_WINDOW_TICKS * self.ts_s)

    def _is_resend(self, msg: can.Message) -> bool:
        """A lockstep plant repeating the SENSORS frame already answered (it waits for an answer, e.g.
        after DISABLE): the repeat is rejected as a repeated counter, and the same answer goes out again."""
        return (msg.arbitration_id == self.codec.ids[Msg.SENSORS] and self._sensors is not None
                and msg.data == self._sensors_raw)

    def shutdown(self) -> None:
        """Zero voltage, final status and heartbeat with state STOPPED."""
        seq = self._sensors[0] if self._sensors is not None else 0
        self.send_voltage(seq, 0.0, 0.0)
        if self.state is not NodeState.FAULT:
            self.state = NodeState.STOPPED
        values = self.status_values()
        self._send(Msg.CTRL_STATUS, self.codec.encode_page(Msg.CTRL_STATUS, 0, values))
        self.send_heartbeat()

    # -- report --------------------------------------------------------------------------------

    def report(self) -> dict:
        """Control metrics over the recorded ticks plus bus counters and faults."""
        columns = self.trace.view()
        metrics = scenario_metrics(self.scenario, columns) if self.trace.rows >= 2 else {}
        rx = self.receiver.counters
        plant_lost = self.plant_rx.get("rx_lost", 0)
        return {
            "controller": self.task.controller_name,
            **metrics,
            "ticks": self.trace.rows,
            "frames_lost": rx.lost + plant_lost,
            "frames": {
                "controller_rx": rx.as_dict(),
                "plant_rx": dict(self.plant_rx),
                "send_errors": self.send_errors,
                "receive_errors": self.receive_errors,
                "bus": self.monitor.snapshot(),
            },
            "state": self.state.name,
            "faults": list(self.fault_log),
            **self._timing_report(),
        }

    def _timing_report(self) -> dict:
        """Loop timing of a real-time run (lockstep runs have no deadlines: 0 misses, no lateness)."""
        summary = self.timing
        if summary is None:
            return {"deadline_misses": 0, "lateness_p99_us": None, "lateness_max_us": None}
        return {
            "timing": summary.to_dict(),
            "deadline_misses": summary.deadline_misses,
            "lateness_p50_us": summary.lateness_p50_s * 1e6,
            "lateness_p99_us": summary.lateness_p99_s * 1e6,
            "lateness_max_us": summary.lateness_max_s * 1e6,
        }
