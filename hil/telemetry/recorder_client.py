"""Telemetry and the CAN log off the control loop: a recorder process fed through shared-memory rings.

`RecorderProcess(spec, …)` starts ``python -m hil.telemetry.recorder_process`` with its rings
(hil.telemetry.shm_ring): per recorder prefix one ring of controller rows and one of plant truth,
one of occasional messages, and with a CAN log one of frames.  That process opens the Rerun sink
and the log file, and every 0.5 s (recorder_process.BATCH_PERIOD_S) drains the rings, ships the rows (hil.telemetry.recorder, the
same code as in-process), flushes the file, and only then counts them shipped — a shipped row is
in the file.  The control loop's process shares no interpreter lock with it.

The loop's side is `ShmRecorder` (TelemetryRecorder's calls: `record_controller`, `record_plant`,
`event`, `log_parameters`, `stats`, `close`) and `ShmFrameLog` (drivers.canlog.FrameLog's `add`,
`stats`, `close`): one `deque.append` per row or frame, as the in-process recorder — packing a row
into shared memory in the tick would cost 3–4 µs there (a cold `struct.pack_into`, measured).  A
packer thread of this process moves them into the rings every PACK_PERIOD_S, in slices of at most
PACK_SLICE_S with a PACK_PAUSE_S sleep between: it holds the interpreter lock for microseconds at a
time, mostly while the loop sleeps, and does nothing else (no Rerun, no file).  A full ring (the
recorder process stalled or died) drops the row and counts it; the loop goes on.  `RecorderProcess.close()` tells the process to finish and waits for
it; if it died (even by SIGKILL) the stats say how (`recorder_exit`) and from which bench time the
telemetry was lost (`lost_from_t_s`: the first row it had not confirmed shipped — the recording holds
every row before it, and may hold that last batch too if the process died between writing and
counting it); what it shipped before is readable.
"""

from __future__ import annotations

import json
import os
import pickle
import select
import subprocess
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import can

from drivers.canlog import channel_number
from drivers.periodic import PeriodicThread
from hil.errors import BenchError, exit_text
from hil.telemetry import signals as sig
from hil.telemetry.shm_ring import CAN_FRAME, CONTROLLER_ROW, CONTROLLER_VALUES, HAS_BUS, HAS_LOOP, HEADER_BYTES, MESSAGE_BYTES, \
    MESSAGE_HEAD, PLANT_ROW, SEQUENCE, Ring

#: ring capacities: 2^17 rows ≈ 2 min of backlog at 1 kHz (the in-process recorder's cap); frames for 4.3 per tick
CONTROLLER_CAPACITY = 1 << 17
PLANT_CAPACITY = 1 << 17
FRAME_CAPACITY = 1 << 19
MESSAGE_CAPACITY = 256
#: the records one message may take at most (a run's report document: ≈ 20 kB at most today)
MESSAGE_PARTS_MAX = 64
#: the packer thread moves queued rows into the rings this often [s], in slices of this much work with a pause between
PACK_PERIOD_S = 0.005
PACK_SLICE_S = 20e-6
PACK_PAUSE_S = 50e-6
#: rows queued for the packer at most (2 min at 1 kHz, as the in-process recorder); beyond it a row is dropped
MAX_BACKLOG_ROWS = 120_000
#: how long the recorder process may take to open its sink and say so [s] (the micro-VM is slow)
START_TIMEOUT_S = 120.0
#: how long close() waits for the recorder process to ship the rest and exit [s]
FINISH_TIMEOUT_S = 120.0
_NO_LOOP = (0.0,) * len(sig.LOOP)
_NO_BUS = (0.0,) * len(sig.BUS)


class _Producer:
    """The loop's end of one ring: the next index and the consumer's last known progress, cached."""

    def __init__(self, ring: Ring) -> None:
        self.ring = ring
        self.buf = ring.buf
        self.capacity = ring.capacity
        self.mask = ring.capacity - 1
        self.size = ring.record_size
        self.next = 0
        self.consumed = 0
        self.dropped = 0
        self.first_dropped_t_s: float | None = None

    def has_room(self, records: int = 1) -> bool:
        """True if `records` more records fit (re-reads the consumer's index only when the cached one says full)."""
        if self.next + records - self.consumed <= self.capacity:
            return True
        self.consumed = self.ring.consumed()
        return self.next + records - self.consumed <= self.capacity

    def drop(self, t_s: float) -> None:
        self.dropped += 1
        if self.first_dropped_t_s is None:
            self.first_dropped_t_s = t_s

    def first_unshipped_t_s(self, row) -> float | None:
        """Bench time of the first record not shipped: still in the ring, or the first one dropped."""
        shipped = self.ring.counter("shipped")
        if shipped < self.next and self.next - shipped <= self.capacity:
            return row.unpack_from(self.buf, self.ring.offset(shipped))[0]
        return self.first_dropped_t_s


@dataclass(frozen=True)
class RecorderOutcome:
    """How the recorder process ended, as the loop's side saw it: its exit, its last status, what it shipped."""

    exit: str | None
    status: dict
    shipped: dict[str, int]
    lost_from_t_s: dict[str, float | None]
    pack_errors: int = 0
    last_pack_error: str = ""


class ShmRecorder:
    """TelemetryRecorder's interface for the loop, writing into the recorder process's rings of one prefix."""

    def __init__(self, prefix: str, controller: Ring, plant: Ring, messages: _MessageChannel) -> None:
        self.prefix = prefix
        self._ctrl = _Producer(controller)
        self._plant = _Producer(plant)
        self._ctrl_q: deque = deque()
        self._plant_q: deque = deque()
        self._messages = messages
        self._outcome: RecorderOutcome | None = None

    # ---- tick side -------------------------------------------------------------------------
    def record_controller(self, t_s: float, values: tuple, loop: tuple | None = None, bus: tuple | None = None) -> None:
        """One row (hil.telemetry.signals CONTROLLER + OBSERVER order, optional LOOP and BUS tuples), queued.

        The first call checks the row's length (ValueError naming the signals), as TelemetryRecorder does."""
        if len(values) != CONTROLLER_VALUES:
            raise ValueError(f"record_controller: a controller row has {CONTROLLER_VALUES} values, "
                             f"got {len(values)}; pass controller.signals.snapshot()")
        self.record_controller = self._record_controller
        self._record_controller(t_s, values, loop, bus)

    def _record_controller(self, t_s: float, values: tuple, loop: tuple | None = None, bus: tuple | None = None) -> None:
        q = self._ctrl_q
        if len(q) < MAX_BACKLOG_ROWS:
            q.append((t_s, values, loop, bus))
        else:
            self._ctrl.drop(t_s)

    def record_plant(self, t_s: float, row: tuple) -> None:
        """One row of plant truth (hil.telemetry.signals.PLANT order), queued."""
        q = self._plant_q
        if len(q) < MAX_BACKLOG_ROWS:
            q.append((t_s, row))
        else:
            self._plant.drop(t_s)

    # ---- packer side ----------------------------------------------------------------------
    def _pack_controller(self, item: tuple, _pack=CONTROLLER_ROW.pack_into) -> None:
        t_s, values, loop, bus = item
        p = self._ctrl
        i = p.next
        if i - p.consumed >= p.capacity and not p.has_room():
            p.drop(t_s)
            return
        present = (HAS_LOOP if loop is not None else 0) | (HAS_BUS if bus is not None else 0)
        _pack(p.buf, HEADER_BYTES + (i & p.mask) * p.size, t_s, float(present), *values, *(loop or _NO_LOOP),
              *(bus or _NO_BUS), i + 1)
        p.next = i + 1

    def _pack_plant(self, item: tuple, _pack=PLANT_ROW.pack_into) -> None:
        t_s, row = item
        p = self._plant
        i = p.next
        if i - p.consumed >= p.capacity and not p.has_room():
            p.drop(t_s)
            return
        _pack(p.buf, HEADER_BYTES + (i & p.mask) * p.size, t_s, *row, i + 1)
        p.next = i + 1

    # ---- occasional ------------------------------------------------------------------------
    def event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """A text event at bench time t_s (state change, fault), shipped by the recorder process."""
        self._messages.send(self.prefix, "event", (t_s, text, level))

    def log_parameters(self, kind: str, pars, other=None) -> None:
        """Static machine data (a dataclass) under params/<kind>/…, as TelemetryRecorder.log_parameters."""
        self._messages.send(self.prefix, "log_parameters", (kind, pars, other))

    def log_report(self, document: str, scalars: dict[str, float]) -> None:
        """The run's report under report/…, as TelemetryRecorder.log_report."""
        self._messages.send(self.prefix, "log_report", (document, scalars))

    # ---- end -------------------------------------------------------------------------------
    def stats(self) -> dict:
        """Rows recorded / shipped / dropped (final once the recorder process has ended), and if it died, how and
        from which bench time on telemetry was lost."""
        recorded = (self._ctrl.next + self._plant.next + self._ctrl.dropped + self._plant.dropped
                    + len(self._ctrl_q) + len(self._plant_q))
        outcome = self._outcome
        if outcome is None:
            shipped = self._ctrl.ring.counter("shipped") + self._plant.ring.counter("shipped")
            return {"recorder": "process", "rows_recorded": recorded, "rows_shipped": shipped,
                    "rows_dropped": self._ctrl.dropped + self._plant.dropped}
        status = outcome.status.get("prefixes", {}).get(self.prefix, {})
        shipped = outcome.shipped[self.prefix]
        return {"recorder": "process", "rows_recorded": recorded, "rows_shipped": shipped,
                "rows_dropped": recorded - shipped, "batches_sent": status.get("batches_sent", 0),
                "ship_cpu_s": status.get("ship_cpu_s", 0.0),
                "ship_errors": status.get("ship_errors", 0) + outcome.pack_errors,
                "last_ship_error": status.get("last_ship_error", "") or outcome.last_pack_error,
                "recorder_exit": outcome.exit,
                "lost_from_t_s": outcome.lost_from_t_s[self.prefix]}

    def _seal(self, outcome: RecorderOutcome) -> None:
        self._outcome = outcome

    def _finish(self) -> None:
        self._ctrl.ring.set_closing()
        self._plant.ring.set_closing()

    def _shipped_and_lost(self) -> tuple[int, float | None]:
        shipped = self._ctrl.ring.counter("shipped") + self._plant.ring.counter("shipped")
        lost = [t for t in (self._ctrl.first_unshipped_t_s(CONTROLLER_ROW), self._plant.first_unshipped_t_s(PLANT_ROW))
                if t is not None]
        return shipped, min(lost) if lost else None

    def close(self) -> None:
        """Nothing: the RecorderProcess closes its recorders (TelemetryRecorder's call, for the same callers)."""


class _MessageChannel:
    """Occasional messages (events, static data) to the recorder process; any thread, under a lock."""

    def __init__(self, ring: Ring) -> None:
        self._producer = _Producer(ring)
        self._lock = threading.Lock()

    @property
    def dropped(self) -> int:
        return self._producer.dropped

    def send(self, prefix: str, method: str, args: tuple) -> None:
        """One message; a payload longer than a record goes as consecutive parts, all or none (a full ring drops
        the whole message and counts it once)."""
        payload = pickle.dumps((prefix, method, args))
        room = MESSAGE_BYTES - MESSAGE_HEAD.size - SEQUENCE.size
        parts = [payload[i:i + room] for i in range(0, len(payload), room)]
        if len(parts) > MESSAGE_PARTS_MAX:
            raise ValueError(f"telemetry message {method!r} is {len(payload)} bytes, more than "
                             f"{MESSAGE_PARTS_MAX} records of {room}")
        with self._lock:
            p = self._producer
            if not p.has_room(len(parts)):
                p.drop(float("nan"))
                return
            for i, part in enumerate(parts):
                offset = p.ring.offset(p.next)
                MESSAGE_HEAD.pack_into(p.buf, offset, len(part), i + 1 < len(parts))
                start = offset + MESSAGE_HEAD.size
                p.buf[start:start + len(part)] = part
                SEQUENCE.pack_into(p.buf, offset + p.size - SEQUENCE.size, p.next + 1)  # last: the record is whole
                p.next += 1

    def finish(self) -> None:
        self._producer.ring.set_closing()


class ShmFrameLog:
    """drivers.canlog.FrameLog's interface (`add`, `stats`, `close`) over a ring the recorder process writes out."""

    def __init__(self, path: Path, channel: str | int, ring: Ring) -> None:
        self.path = path
        self.channel = channel
        self.format = path.suffix.lower()
        self._producer = _Producer(ring)
        self._queue: deque[can.Message] = deque()
        #: the per-frame call of drivers.canlog.LoggedBus: queue one frame
        self.add = self._queue.append
        self._final: dict | None = None

    def _pack_frame(self, msg: can.Message, _pack=CAN_FRAME.pack_into) -> None:
        p = self._producer
        i = p.next
        if i - p.consumed >= p.capacity and not p.has_room():
            p.dropped += 1
            return
        flags = (msg.is_rx | msg.is_extended_id << 1 | msg.is_remote_frame << 2 | msg.is_error_frame << 3
                 | msg.is_fd << 4 | msg.bitrate_switch << 5 | msg.error_state_indicator << 6)
        _pack(p.buf, HEADER_BYTES + (i & p.mask) * p.size, msg.timestamp, msg.arbitration_id, flags, msg.dlc,
              bytes(msg.data), i + 1)
        p.next = i + 1

    def stats(self) -> dict:
        """As FrameLog.stats(): while the recorder process runs, frames it has not written yet are `frames_queued`
        (not lost: a report judged before it ends must not read them as dropped); once it has ended, final, and
        what it never wrote is dropped."""
        if self._final is not None:
            return self._final
        ring = self._producer.ring
        rx, tx = ring.counter("frames_rx"), ring.counter("frames_tx")
        return self._stats(rx, tx, 0, self._producer.next - rx - tx + len(self._queue), "")

    def _stats(self, rx: int, tx: int, not_written: int, queued: int, error: str) -> dict:
        return {"path": str(self.path), "format": self.format.lstrip("."), "channel": self.channel,
                "channel_number": channel_number(self.channel), "frames_rx": rx, "frames_tx": tx, "frames_written": rx + tx,
                "frames_dropped": self._producer.dropped + not_written, "frames_queued": queued, "write_error": error,
                "recorder": "process"}

    def _seal(self, error: str) -> None:
        ring = self._producer.ring
        rx, tx = ring.counter("frames_rx"), ring.counter("frames_tx")
        self._final = self._stats(rx, tx, self._producer.next - rx - tx + len(self._queue), 0, error)

    def close(self) -> None:
        """No more frames: the recorder process writes what is queued and closes the file."""
        self._producer.ring.set_closing()


class RecorderProcess:
    """The recorder process and its rings: `recorders[prefix]` for the loop, `frame_log` for a CAN log."""

    def __init__(self, spec, *, save_path: Path, prefixes: tuple[str, ...] = ("",), recording_id: str | None = None,
                 blueprint: bool = True, can_log: tuple[Path, str | int] | None = None) -> None:
        """`spec`: a hil.telemetry.sink.SinkSpec ("off" with a CAN log: the process writes only the log);
        `save_path`: where `save` without a path writes (and live sinks tee); `can_log`: (path, channel) or None."""
        self._rings: list[Ring] = []
        rings = {p: (self._ring(CONTROLLER_ROW.size, CONTROLLER_CAPACITY), self._ring(PLANT_ROW.size, PLANT_CAPACITY))
                 for p in prefixes}
        messages = self._ring(MESSAGE_BYTES, MESSAGE_CAPACITY)
        frames = self._ring(CAN_FRAME.size, FRAME_CAPACITY) if can_log is not None else None
        config = {
            "parent_pid": os.getpid(),
            "sink": {"kind": spec.kind, "url": spec.url, "path": str(spec.path) if spec.path else None},
            "save_path": str(save_path), "recording_id": recording_id, "blueprint": blueprint,
            "rings": {p: [c.name, pl.name] for p, (c, pl) in rings.items()},
            "capacities": {"controller": CONTROLLER_CAPACITY, "plant": PLANT_CAPACITY, "message": MESSAGE_CAPACITY,
                           "frame": FRAME_CAPACITY},
            "messages": messages.name,
            "can_log": None if can_log is None else {"ring": frames.name, "path": str(can_log[0]), "channel": can_log[1]},
        }
        self.proc = subprocess.Popen([sys.executable, "-m", "hil.telemetry.recorder_process", json.dumps(config)],
                                     stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, text=True)
        status = self._read_status(START_TIMEOUT_S)
        if status is None or "error" in status:
            try:
                self.proc.wait(1.0)
            except subprocess.TimeoutExpired:
                pass
            why = status["error"] if status else self._why()
            self._abandon()
            raise BenchError(f"the telemetry recorder process did not start: {why}")
        self.save_path = Path(status["save_path"]) if status.get("save_path") else None
        self.recording_id = status.get("recording_id")
        self._messages = _MessageChannel(messages)
        self.recorders = {p: ShmRecorder(p, c, pl, self._messages) for p, (c, pl) in rings.items()}
        self.frame_log = None if frames is None else ShmFrameLog(Path(can_log[0]), can_log[1], frames)
        self.outcome: RecorderOutcome | None = None
        # (queue, pack one item, count one item that could not be packed)
        self._sources = [(r._ctrl_q, r._pack_controller, lambda item, r=r: r._ctrl.drop(item[0]))  # noqa: SLF001
                         for r in self.recorders.values()]
        self._sources += [(r._plant_q, r._pack_plant, lambda item, r=r: r._plant.drop(item[0]))  # noqa: SLF001
                          for r in self.recorders.values()]
        if self.frame_log is not None:
            log = self.frame_log
            self._sources.append((log._queue, log._pack_frame, lambda _msg: log._producer.drop(0.0)))  # noqa: SLF001
        self.pack_errors = 0
        self.last_pack_error = ""
        self._packer = PeriodicThread("telemetry-packer", PACK_PERIOD_S, self._pack_period)

    # ---- the packer thread -------------------------------------------------------------------
    def _pack_period(self) -> None:
        self.pack_pending(PACK_SLICE_S)

    def pack_pending(self, slice_s: float | None = None) -> None:
        """Move every queued row and frame into its ring; with `slice_s`, sleep PACK_PAUSE_S after each
        `slice_s` of work, so that a waking loop waits for the interpreter lock one slice at most."""
        clock = time.perf_counter
        slice_end = clock() + slice_s if slice_s is not None else float("inf")
        for queue, pack, lost in self._sources:
            for _ in range(len(queue)):
                item = queue.popleft()
                try:
                    pack(item)
                except Exception as exc:  # noqa: BLE001 - a malformed row is counted; the packer goes on
                    lost(item)
                    self.pack_errors += 1
                    self.last_pack_error = f"{type(exc).__name__}: {exc}"
                if clock() >= slice_end:
                    time.sleep(PACK_PAUSE_S)
                    slice_end = clock() + slice_s

    def _ring(self, record_size: int, capacity: int) -> Ring:
        ring = Ring.create(record_size, capacity)
        self._rings.append(ring)
        return ring

    def _read_status(self, timeout_s: float) -> dict | None:
        """The recorder process's next JSON status line (None: it exited, or `timeout_s` passed)."""
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        line = self.proc.stdout.readline() if ready else ""
        try:
            return json.loads(line) if line else None
        except ValueError:
            return None

    def _why(self) -> str:
        rc = self.proc.poll()
        return "no answer" if rc is None else exit_text(rc)

    def _abandon(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self.proc.stdout.close()
        for ring in self._rings:
            ring.close()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc.poll() is None

    def close(self) -> None:
        """Tell the recorder process to ship the rest and exit, and wait for it (SIGTERM, then SIGKILL, after
        FINISH_TIMEOUT_S). Idempotent. Afterwards every stats() is final."""
        if self.outcome is not None:
            return
        self._packer.stop()
        self.pack_pending()
        for recorder in self.recorders.values():
            recorder._finish()  # noqa: SLF001 - the process's own recorders
        self._messages.finish()
        if self.frame_log is not None:
            self.frame_log.close()
        status = self._read_status(FINISH_TIMEOUT_S) if self.alive() else None
        for stop in (None, self.proc.terminate, self.proc.kill):
            if stop is not None:
                stop()
            try:
                self.proc.wait(10.0)
                break
            except subprocess.TimeoutExpired:
                continue
        status = status or {}
        exit_text = None if self.proc.returncode == 0 and status else self._why()
        shipped, lost = {}, {}
        for prefix, recorder in self.recorders.items():
            shipped[prefix], lost[prefix] = recorder._shipped_and_lost()  # noqa: SLF001
        self.outcome = RecorderOutcome(exit_text, status, shipped, lost, self.pack_errors, self.last_pack_error)
        for recorder in self.recorders.values():
            recorder._seal(self.outcome)  # noqa: SLF001
        if self.frame_log is not None:
            error = status.get("write_error", "") or (f"the recorder process {exit_text}" if exit_text else "")
            self.frame_log._seal(error)  # noqa: SLF001
        self.proc.stdout.close()
        for ring in self._rings:
            ring.close()

    def __enter__(self) -> RecorderProcess:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
