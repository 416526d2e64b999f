"""Open-loop replay of a CAN log: the recorded inputs of one node fed to a fresh node of the same class
(ControllerNode, PlantNode) on a stand-in bus, its answers compared.

- Controller (`replay_controller`): each logged VOLTAGE answers one SENSORS frame (its ``seq_echo``);
  that SENSORS frame, once the Receiver's checks passed it, is answered by a ControllerNode built from
  the scenario on a stand-in bus (`ControllerNode.answer`: k unwrapped from the 4-bit seq, the clock
  started at the first SENSORS answered while RUNNING, t = (k − k0)·Ts, ``ControlTask.step``, the
  RANGE check of ``send_voltage``), and the VOLTAGE frame it sends is compared with the logged one.
  HOST_COMMAND frames (enable, disable, clear, set speed, select controller) and the plant's state
  frames (a plant fault trips PEER) go to the node's own `handle`, in log order.  Whether the node
  started RUNNING (`up`, `controller --enable`) or DISABLED is read from its first state report
  (CTRL_STATUS page 0 or HEARTBEAT_CTRL).  A fault the node latched for a reason a log cannot show
  (watchdog, bus, plant gone) is taken from its state reports: from that report on the node is in
  FAULT too, and the zero answers just before it are left out of the comparison (they follow the trip);
  a report of NONFINITE or RANGE only is not taken over (the replayed node must trip there itself).
  Repeated answers (a lockstep resend, the zero frame at shutdown) are not ticks.
- Plant (`replay_plant`): the logged frames the plant consumes (VOLTAGE, HOST_COMMAND,
  HEARTBEAT_CTRL) go to a plant emulator node built from the scenario, period by period, and the
  SENSORS it sends are compared with the logged ones.  Lockstep is exact: SENSORS k, the frames
  logged up to SENSORS k+1, one period integrated.  Real time is the same cut (a frame logged
  between SENSORS k−1 and k is applied from plant tick k·divider on); a real-time answer that
  arrived mid-period, or a deadline the plant skipped, is not in a log, so it may differ there.

Values are compared as they are on the wire: both sides are encoded and decoded with the DBC's
scaling, and a tick diverges when an axis differs by more than `tolerance_lsb` of its LSB.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from drivers.canlog import read_channel
from drivers.e2e import COUNTER_MODULO
from drivers.protocol import Codec, Fault, Msg, NodeState, Receiver, frame_id
from hil.config.plant import node_cfg_from_scenario
from hil.config.scenario import Scenario
from hil.engine.controller_node import CONSUMES as CONTROLLER_CONSUMES
from hil.engine.controller_node import ControllerNode
from hil.errors import BenchError
from plant_emulator.node import CONSUMES as PLANT_CONSUMES
from plant_emulator.node import PlantNode

VOLTAGE_SIGNALS = ("u_alpha", "u_beta")
SENSOR_SIGNALS = ("i_a", "i_b", "theta_e", "omega_m")
#: signals that are angles: a difference wraps at the signal's span
_ANGLES = {"theta_e": 2.0 * math.pi}


@dataclass(frozen=True)
class LoggedFrame:
    """One frame of this bench's node in a CAN log: its kind, payload, timestamp [s] and channel number
    (drivers.canlog.channel_number: 0 for vcan0, CAN 1 in Vector's tools; None when unknown)."""

    msg: Msg
    data: bytes
    timestamp_s: float
    channel: int | None = None


def read_can_log(path: str | Path, node_id: int = 1, *, channel: int | None = None,
                 csv_channel: int | None = None) -> list[LoggedFrame]:
    """The data frames of bench `node_id` in the CAN log `path`, in file order (python-can's can.LogReader
    picks the format by suffix), of either profile: the CAN FD profile's SENSORS_FD and VOLTAGE_FD have IDs of
    their own (a replay decodes them with the scenario's profile, [run] fd).  Each frame's channel is the same
    number in every format (drivers.canlog.read_channel); a CSV log has none and holds one bus: its frames get
    `csv_channel` (the run's, report.json's ``can_log.channel_number``).  `channel`: only that channel's frames
    (a CSV's all when `csv_channel` is None); None: the bench's frames must all be on one channel.  BenchError naming the file when it
    cannot be read, holds none, or holds the node's frames on several channels without `channel`."""
    path = Path(path)
    if not path.is_file():
        raise BenchError(f"{path}: no such CAN log file")
    msg_of_id = {fid: msg for fd in (False, True) for msg, fid in Codec(node_id, fd=fd).ids.items()}
    suffix = path.suffix.lower()
    frames = []
    try:
        with can.LogReader(path) as reader:
            for msg in reader:
                if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
                    continue
                kind = msg_of_id.get(msg.arbitration_id)
                if kind is None:
                    continue
                number = read_channel(suffix, msg.channel)
                if number is None:
                    number = csv_channel
                if channel is not None and number is not None and number != channel:
                    continue
                frames.append(LoggedFrame(kind, bytes(msg.data), float(msg.timestamp), number))
    except ValueError as exc:
        raise BenchError(f"{path}: cannot read it as a CAN log: {exc}") from None
    except Exception as exc:  # a truncated or foreign file: each reader fails its own way
        raise BenchError(f"{path}: cannot read it as a CAN log ({type(exc).__name__}: {exc})") from None
    if not any(f.msg is Msg.SENSORS for f in frames):
        on = "" if channel is None else f" on channel {channel}"
        raise BenchError(f"{path}: no SENSORS frames of node {node_id}{on} (ID {frame_id(node_id, Msg.SENSORS):#05x}, "
                         f"CAN FD profile {frame_id(node_id, Msg.SENSORS, fd=True):#05x}); "
                         "is it a bench log, and the right --node-id" + ("?" if channel is None else " and --channel?"))
    channels = sorted({f.channel for f in frames if f.channel is not None})
    if channel is None and len(channels) > 1:
        raise BenchError(f"{path}: frames of node {node_id} on channels {', '.join(map(str, channels))} "
                         "(0 is Vector's CAN 1); pick one with --channel N")
    return frames


@dataclass(frozen=True)
class Comparison:
    """Logged and replayed values of one node, row by row, and where they part.

    `tick`: the node's tick (controller: k − k0, the trace row; plant: the period k) of each row;
    `t_s`: its bench time; `logged`, `replayed`: (rows, signals) as decoded from the wire;
    `compared`: rows inside the comparison (False: after a fault the log cannot explain);
    `lsb`: each signal's resolution on the wire; `tolerance_lsb`: what still counts as equal.
    """

    node: str
    signals: tuple[str, ...]
    units: tuple[str, ...]
    lsb: tuple[float, ...]
    tick: np.ndarray
    t_s: np.ndarray
    logged: np.ndarray
    replayed: np.ndarray
    compared: np.ndarray
    tolerance_lsb: float = 1.0
    notes: tuple[str, ...] = field(default_factory=tuple)

    @property
    def delta(self) -> np.ndarray:
        """replayed − logged per row and signal (angles wrapped to ±half a turn)."""
        d = self.replayed - self.logged
        for j, name in enumerate(self.signals):
            if name in _ANGLES:
                span = _ANGLES[name]
                d[:, j] = (d[:, j] + span / 2) % span - span / 2
        return d

    @property
    def diverged(self) -> np.ndarray:
        """Per row: some signal differs by more than `tolerance_lsb` LSB (rows outside the comparison: False)."""
        within = np.abs(self.delta) <= (self.tolerance_lsb + 1e-6) * np.asarray(self.lsb)
        return self.compared & ~within.all(axis=1)

    @property
    def first_divergent_row(self) -> int | None:
        rows = np.flatnonzero(self.diverged)
        return int(rows[0]) if rows.size else None

    @property
    def agree(self) -> bool:
        return self.first_divergent_row is None

    def summary(self) -> dict:
        """The verdict: rows compared, bit-exact or not, max |Δ| per signal, the first divergent tick."""
        delta = np.abs(self.delta[self.compared])
        row = self.first_divergent_row
        first = None
        if row is not None:
            first = {"tick": int(self.tick[row]), "t_s": float(self.t_s[row]),
                     **{f"{name}_logged": float(self.logged[row, j]) for j, name in enumerate(self.signals)},
                     **{f"{name}_replayed": float(self.replayed[row, j]) for j, name in enumerate(self.signals)}}
        return {
            "node": self.node,
            "rows": int(len(self.tick)),
            "rows_compared": int(self.compared.sum()),
            "agree": self.agree,
            "bit_exact": bool(delta.size == 0 or not delta.any()),
            "tolerance_lsb": self.tolerance_lsb,
            "max_abs_delta": {name: float(delta[:, j].max()) if delta.size else 0.0
                              for j, name in enumerate(self.signals)},
            "units": dict(zip(self.signals, self.units)),
            "lsb": dict(zip(self.signals, self.lsb)),
            "first_divergent": first,
            "notes": list(self.notes),
        }


def _lsb_and_units(codec: Codec, msg: Msg, names: Sequence[str]) -> tuple[tuple[float, ...], tuple[str, ...]]:
    signals = [codec.message(msg).get_signal_by_name(n) for n in names]
    return tuple(abs(s.scale) for s in signals), tuple(s.unit or "" for s in signals)


class _LogBus:
    """A stand-in bus for a replayed node: `recv` hands out the frames released so far (those of
    `consumes`), `send` keeps the last frame of `kept`, which `take` hands over."""

    def __init__(self, codec: Codec, consumes: Iterable[Msg], kept: Msg) -> None:
        self._ids = {msg: codec.ids[msg] for msg in consumes}
        self._fd = codec.is_fd
        self._kept_id = codec.ids[kept]
        self._pending: list[can.Message] = []
        self._next = 0
        self._sent: bytes | None = None

    def release(self, frames: Iterable[LoggedFrame]) -> None:
        for f in frames:
            if f.msg in self._ids:
                self._pending.append(can.Message(arbitration_id=self._ids[f.msg], data=f.data, is_extended_id=False,
                                                 is_fd=self._fd[f.msg], timestamp=f.timestamp_s))

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if self._next < len(self._pending):
            self._next += 1
            return self._pending[self._next - 1]
        return None

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.arbitration_id == self._kept_id:
            self._sent = bytes(msg.data)

    def take(self) -> bytes | None:
        """The `kept` frame the node sent since the last call (None: it sent none)."""
        sent, self._sent = self._sent, None
        return sent

    @property
    def state(self) -> can.BusState:
        return can.BusState.ACTIVE

    def shutdown(self) -> None:
        """Nothing to release."""


# ---- controller ------------------------------------------------------------------------------

#: faults the replayed node reaches from the logged inputs alone (its control step): a state report
#: latching only these is not taken over — the node must trip there itself, or the answers diverge
_FAULTS_FROM_THE_LOG = Fault.NONFINITE | Fault.RANGE


def _first_state_report(frames: Iterable[LoggedFrame], codec: Codec) -> NodeState | None:
    """The controller's state in its first CTRL_STATUS page 0 or HEARTBEAT_CTRL, unless a HOST_COMMAND came first."""
    for frame in frames:
        if frame.msg is Msg.HOST_COMMAND:
            return None
        report = _reported_state(frame, codec)
        if report is not None:
            return report[0]
    return None


def _reported_state(frame: LoggedFrame, codec: Codec) -> tuple[NodeState, Fault] | None:
    """(state, fault bits) a CTRL_STATUS page 0 or HEARTBEAT_CTRL frame reports (None for other frames, bad ones)."""
    if frame.msg not in (Msg.CTRL_STATUS, Msg.HEARTBEAT_CTRL):
        return None
    try:
        values = codec.decode(frame.msg, frame.data)
    except Exception:  # noqa: BLE001 - a frame the node would not have sent: no report
        return None
    if frame.msg is Msg.CTRL_STATUS and int(values["page"]) != 0:
        return None
    return NodeState(int(values["state"])), Fault(int(values["faults"]))


def replay_controller(frames: Sequence[LoggedFrame], scenario: Scenario, *, controller: str | None = None,
                      node_id: int = 1, tolerance_lsb: float = 1.0) -> Comparison:
    """Feed the logged SENSORS frames to the scenario's controller (or `controller`) and compare its VOLTAGE answers."""
    codec = Codec(node_id, fd=scenario.run.fd)
    first_state = _first_state_report(frames, codec)
    bus = _LogBus(codec, (), kept=Msg.VOLTAGE)
    node = ControllerNode(bus, Codec(node_id, fd=scenario.run.fd), scenario, controller=controller)
    if first_state is NodeState.RUNNING:
        node.enable()
    sensors_receiver = Receiver(codec, (Msg.SENSORS,))
    ids = {msg: codec.ids[msg] for msg in CONTROLLER_CONSUMES}
    notes = [f"controller {node.task.controller_name}, started "
             f"{'RUNNING' if first_state is NodeState.RUNNING else 'DISABLED'} (the node's first state report)"]
    accepted: dict[int, tuple[int, tuple, int]] = {}  # seq → (index of the accepted SENSORS frame, values, CRC byte)
    n_accepted = 0
    answered = -1
    ks: list[int] = []
    rows: list[int | None] = []
    logged: list[tuple[float, float]] = []
    replayed: list[tuple[float, float]] = []
    compared: list[bool] = []
    since_report = 0  # rows since the node's last state report
    for frame in frames:
        kind = frame.msg
        if kind is Msg.SENSORS:
            got = sensors_receiver.receive(ids[kind], frame.data)
            if got is not None:
                codec.keep_challenge(frame.data)  # the logged answers' CRC covers it
                accepted[got[1][0]] = (n_accepted, got[1], codec.sensors_challenge(frame.data))
                n_accepted += 1
        elif kind in ids:
            node.handle(can.Message(arbitration_id=ids[kind], data=frame.data, is_extended_id=False))
        elif kind is Msg.VOLTAGE:
            try:
                seq_echo, _, u_alpha, u_beta = codec.decode_voltage(frame.data)
            except Exception:  # noqa: BLE001 - not a frame the node sent
                continue
            index, sensors, challenge = accepted.get(seq_echo, (-1, None, 0))
            if sensors is None or index <= answered:
                continue  # a repeated answer (lockstep resend, zero at shutdown, watchdog zero)
            answered = index
            row = node.answer(sensors, challenge)
            _, _, u_alpha_r, u_beta_r = codec.decode_voltage(bus.take())
            ks.append(node.k)
            rows.append(row)
            logged.append((u_alpha, u_beta))
            replayed.append((u_alpha_r, u_beta_r))
            compared.append(True)
            since_report += 1
        else:
            report = _reported_state(frame, codec)
            if report is None:
                continue
            state, faults = report
            if (state is NodeState.FAULT and node.state is not NodeState.FAULT
                    and (not faults or faults & ~_FAULTS_FROM_THE_LOG)):
                _leave_out_zero_answers(logged, compared, since_report)
                node.state = NodeState.FAULT  # latched for a reason the log cannot show: no fault bit to add
                notes.append(f"the recorded node reports FAULT after tick {_last_tick(rows)}; "
                             "its zero answers since its previous state report are not compared")
            since_report = 0
    if not ks:
        raise BenchError("the log has no VOLTAGE frame answering a SENSORS frame: nothing to compare "
                         "(a log of this controller node, or of the whole bus, has both)")
    notes.extend(node.fault_log)
    lsb, units = _lsb_and_units(codec, Msg.VOLTAGE, VOLTAGE_SIGNALS)
    k0 = node.k0 if node.k0 is not None else ks[0]
    tick = np.array([k - k0 for k in ks], dtype=np.int64)
    return Comparison("controller", VOLTAGE_SIGNALS, units, lsb, tick, tick * scenario.run.ts_s,
                      np.array(logged, dtype=float), np.array(replayed, dtype=float), np.array(compared, dtype=bool),
                      tolerance_lsb, tuple(notes))


def _leave_out_zero_answers(logged: list, compared: list, window: int) -> None:
    """Exclude the trailing exactly-zero logged answers among the last `window` rows (they follow a trip)."""
    for i in range(len(logged) - 1, len(logged) - 1 - window, -1):
        if logged[i] != (0.0, 0.0):
            return
        compared[i] = False


def _last_tick(rows: list) -> str:
    tick = next((r for r in reversed(rows) if r is not None), None)
    return "none" if tick is None else str(tick)


# ---- plant -------------------------------------------------------------------------------------


def _periods(frames: Sequence[LoggedFrame],
             codec: Codec) -> tuple[list[int], list[LoggedFrame], list[list[LoggedFrame]], list[int]]:
    """(k of each logged period, its first SENSORS frame, the frames logged before it since the previous one,
    how often its SENSORS was repeated); a repeated SENSORS frame (a lockstep hand-shake or lost-frame resend:
    same seq) stays in its period and is counted."""
    ks: list[int] = []
    sensors: list[LoggedFrame] = []
    groups: list[list[LoggedFrame]] = [[]]
    repeats: list[int] = []
    k = -1
    for frame in frames:
        if frame.msg is Msg.SENSORS:
            seq = codec.sensors_seq(frame.data)
            if k >= 0 and seq == k % COUNTER_MODULO:
                repeats[-1] += 1
                continue
            k = seq if k < 0 else k + ((seq - k) % COUNTER_MODULO)
            ks.append(k)
            sensors.append(frame)
            groups.append([])
            repeats.append(0)
        else:
            groups[-1].append(frame)
    return ks, sensors, groups, repeats


def replay_plant(frames: Sequence[LoggedFrame], scenario: Scenario, *, node_id: int = 1, mode: str | None = None,
                 tolerance_lsb: float = 1.0) -> Comparison:
    """Feed the logged VOLTAGE (and command) frames to the scenario's plant emulator and compare its SENSORS."""
    codec = Codec(node_id, fd=scenario.run.fd)
    mode = mode or scenario.run.mode
    ks, logged_frames, groups, repeats = _periods(frames, codec)
    cfg = node_cfg_from_scenario(scenario, node_id=node_id)
    bus = _LogBus(codec, PLANT_CONSUMES, kept=Msg.SENSORS)
    node = PlantNode(bus, scenario.plant, cfg)
    notes = [f"plant of {scenario.path}, {mode}"]
    if ks[0] != 0:
        notes.append(f"the log starts at period {ks[0]}: the plant emulator starts at period 0, "
                     "so its SENSORS are compared from there on as if the log had started the run")
    sent = (_plant_lockstep(node, bus, groups, logged_frames, repeats) if mode == "lockstep"
            else _plant_realtime(node, bus, groups, logged_frames))
    decode = codec.decode_sensors
    missing = (math.nan,) * len(SENSOR_SIGNALS)
    logged = np.array([decode(f.data)[1:] for f in logged_frames], dtype=float)
    replayed = np.array([decode(d)[1:] if d is not None else missing for d in sent], dtype=float)
    lsb, units = _lsb_and_units(codec, Msg.SENSORS, SENSOR_SIGNALS)
    tick = np.array(ks, dtype=np.int64)
    return Comparison("plant", SENSOR_SIGNALS, units, lsb, tick, tick * scenario.run.ts_s, logged, replayed,
                      np.ones(len(ks), dtype=bool), tolerance_lsb, tuple(notes))


def _logged_challenge(node, sensors: LoggedFrame) -> None:
    """The logged VOLTAGE answered the logged SENSORS frame: its CRC is the challenge of that seq
    (not the replayed plant's own frame, which may differ by an LSB)."""
    node.codec.keep_challenge(sensors.data)


def _plant_lockstep(node, bus: _LogBus, groups: list[list[LoggedFrame]], logged: list[LoggedFrame],
                    repeats: list[int]) -> list[bytes | None]:
    """hil.engine.loops.run_lockstep without the waiting: start (hold, SENSORS k; its logged repeats counted as
    the recorded plant's re-sends, so the controller's answers to them are duplicates there too), the frames
    logged up to SENSORS k+1 (the first valid VOLTAGE k ends the wait), one period with the voltage held.
    Returns the SENSORS frame of each period (None where the plant sent none)."""
    node.begin_lockstep()
    bus.release(groups[0])
    ts = node.cfg.ts_s
    sent = []
    for k in range(len(logged)):
        node.start(k * ts)
        for _ in range(repeats[k]):
            node.count_resend()
        _logged_challenge(node, logged[k])
        sent.append(bus.take())
        bus.release(groups[k + 1])
        if not node.read(0.0) and node.state is NodeState.RUNNING:
            node.watchdog_expired()  # the recorded plant waited for VOLTAGE k in vain
        node.update()
    return sent


def _plant_realtime(node, bus: _LogBus, groups: list[list[LoggedFrame]],
                    logged: list[LoggedFrame]) -> list[bytes | None]:
    """hil.engine.loops.FixedPeriodTick without the clock: the frames logged before SENSORS k are in at
    plant tick k·divider; every tick reads the newest valid VOLTAGE, then start (hold, SENSORS on a
    control-period boundary) and update (tick-count watchdog, one plant period).
    Returns the SENSORS frame of each period (None where the plant sent none)."""
    cfg = node.cfg
    divider = cfg.plant_period_divider
    dt = cfg.plant_period_s
    node.begin_fixed_period()
    sent = []
    for k in range(len(logged)):
        bus.release(groups[k])
        for i in range(divider):
            node.read(0.0)
            node.start((k * divider + i) * dt)
            if i == 0:
                _logged_challenge(node, logged[k])
                sent.append(bus.take())
            node.update()
    return sent
