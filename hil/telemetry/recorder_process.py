"""The recorder process: drains the loop's shared-memory rings, ships the telemetry, writes the CAN log.

Started by hil.telemetry.recorder_client.RecorderProcess as ``python -m hil.telemetry.recorder_process
CONFIG`` (CONFIG: the JSON the client builds: ring names and capacities, the sink, the CAN log).
It opens the sink and the log, prints one JSON status line on stdout ({"save_path", "recording_id"},
or {"error"}), then every BATCH_PERIOD_S:

1. takes every record committed so far from each ring into a TelemetryRecorder of its prefix
   (controller rows, plant truth, events and static data) or into the CAN log's writer;
2. ships (the recorder's own code), flushes the Rerun stream, and the log file's buffers;
3. only then counts the records shipped in the ring's header and frees their slots.

It ends when the producer has closed every ring and they are empty, or when its parent is gone,
or on SIGTERM (always after shipping what is queued); SIGINT is the parent's to handle (a Ctrl-C
reaches the whole process group).  At the end it prints a final JSON status line: per prefix
batches, shipper CPU and errors; frames received/sent and the log's write error.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import sys
import threading
import time
from pathlib import Path

import can

from hil.telemetry import signals as sig
from hil.telemetry.shm_ring import CAN_FRAME, CONTROLLER_ROW, CONTROLLER_VALUES, HAS_BUS, HAS_LOOP, MESSAGE_BYTES, \
    MESSAGE_HEAD, PLANT_ROW, Ring, frame_kwargs

#: the recorder process drains and ships this often [s]: 500 rows a batch at 1 kHz.  Rerun (0.41, FileSink) keeps an
#: index entry per chunk (one chunk per signal and batch) in memory until the file is closed, so the batch size sets
#: the recorder's memory growth: 50-ms batches grew it 0.15 kB per row and wrote 1.1 kB per row, 0.5-s batches 0.025
#: and 0.5 (docs/telemetry.md); the live viewer is that much behind
BATCH_PERIOD_S = 0.5
_FLUSH_TIMEOUT_S = 10.0
#: the recorder process runs this much nicer than the bench: on a busy host the scheduler gives the control
#: loop's core to the loop first (the rings hold 2 min of rows, so the recorder can wait)
NICENESS = 10


class _Drain:
    """One prefix's rings and the TelemetryRecorder its rows go to."""

    def __init__(self, recorder, controller, plant) -> None:
        self.recorder = recorder
        self.controller = controller
        self.plant = plant

    def take(self) -> tuple[int, int]:
        """Hand every committed row to the recorder; (controller, plant) indices up to which they were taken."""
        rec = self.recorder
        ring = self.controller
        start = ring.consumed()
        end_c = ring.written(start)
        n_loop = len(sig.LOOP)
        for i in range(start, end_c):
            row = CONTROLLER_ROW.unpack_from(ring.buf, ring.offset(i))
            present = int(row[1])
            values = row[2:2 + CONTROLLER_VALUES]
            loop = row[2 + CONTROLLER_VALUES:2 + CONTROLLER_VALUES + n_loop] if present & HAS_LOOP else None
            bus = row[2 + CONTROLLER_VALUES + n_loop:-1] if present & HAS_BUS else None
            rec.record_controller(row[0], values, loop, bus)
        ring = self.plant
        start = ring.consumed()
        end_p = ring.written(start)
        for i in range(start, end_p):
            row = PLANT_ROW.unpack_from(ring.buf, ring.offset(i))
            rec.record_plant(row[0], row[1:-1])
        return end_c, end_p

    def shipped(self, end_c: int, end_p: int) -> None:
        """The rows up to these indices are in the file: count them and free their slots."""
        for ring, end in ((self.controller, end_c), (self.plant, end_p)):
            ring.set_counter("shipped", ring.counter("shipped") + end - ring.consumed())
            ring.set_consumed(end)

    def closed(self) -> bool:
        return all(r.closing() and not r.committed(r.consumed()) for r in (self.controller, self.plant))


class _FrameDrain:
    """The CAN-frame ring and the python-can writer of the log."""

    def __init__(self, ring, path: Path, channel) -> None:
        self.ring = ring
        self.channel = channel
        self.writer = can.Logger(path)
        self.write_error = ""
        self.rx = 0
        self.tx = 0

    def write(self) -> None:
        """Write every committed frame; count them; free their slots (a write error keeps counting them as lost)."""
        ring = self.ring
        start = ring.consumed()
        end = ring.written(start)
        on_message = self.writer.on_message_received
        for i in range(start, end):
            timestamp, arbitration_id, flags, dlc, data, _ = CAN_FRAME.unpack_from(ring.buf, ring.offset(i))
            kwargs = frame_kwargs(flags)
            size = can.util.dlc2len(dlc) if kwargs["is_fd"] else min(dlc, 8)
            msg = can.Message(timestamp=timestamp, arbitration_id=arbitration_id, dlc=dlc, data=data[:size],
                              channel=self.channel, **kwargs)
            if self.write_error:
                continue
            try:
                on_message(msg)
            except Exception as exc:  # noqa: BLE001 - say so in the status; the loop never sees it
                self.write_error = f"{type(exc).__name__}: {exc}"
                continue
            if msg.is_rx:
                self.rx += 1
            else:
                self.tx += 1
        self._flush()
        ring.set_counter("frames_rx", self.rx)
        ring.set_counter("frames_tx", self.tx)
        ring.set_counter("shipped", self.rx + self.tx)
        ring.set_consumed(end)

    def _flush(self) -> None:
        """Put what was written so far into the file: BLF's pending container (python-can has no public call for
        it), then the file's buffer. MF4 is written whole at the end only (asammdf)."""
        if self.write_error:
            return
        writer = self.writer
        try:
            if isinstance(writer, can.BLFWriter):
                writer._flush()  # noqa: SLF001
            file = getattr(writer, "file", None)
            if file is not None and not isinstance(writer, can.MF4Writer):
                file.flush()
        except (OSError, ValueError) as exc:
            self.write_error = f"{type(exc).__name__}: {exc}"

    def closed(self) -> bool:
        return self.ring.closing() and not self.ring.committed(self.ring.consumed())

    def stop(self) -> None:
        try:
            self.writer.stop()
        except Exception as exc:  # noqa: BLE001
            self.write_error = self.write_error or f"{type(exc).__name__}: {exc}"


def _messages(ring, recorders: dict) -> None:
    """Apply every whole committed message (event, static data, report) to its prefix's recorder; a message
    whose later parts are not committed yet stays in the ring for the next call."""
    start = ring.consumed()
    end = ring.written(start)
    payload = bytearray()
    consumed = start
    for i in range(start, end):
        offset = ring.offset(i)
        size, more = MESSAGE_HEAD.unpack_from(ring.buf, offset)
        first = offset + MESSAGE_HEAD.size
        payload += ring.buf[first:first + size]
        if more:
            continue
        prefix, method, args = pickle.loads(bytes(payload))
        getattr(recorders[prefix], method)(*args)
        payload.clear()
        consumed = i + 1
    ring.set_consumed(consumed)


def run(config: dict, status_out) -> int:
    """Drain, ship and write until every ring is closed and empty, the parent is gone, or SIGTERM; 0 when all was shipped."""
    os.nice(NICENESS)
    from hil.telemetry.recorder import TelemetryRecorder  # Rerun: only here, after the status pipe is set up
    from hil.telemetry.sink import SinkSpec, open_sink

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    caps = config["capacities"]
    sink_cfg = config["sink"]
    spec = SinkSpec(sink_cfg["kind"], url=sink_cfg["url"], path=Path(sink_cfg["path"]) if sink_cfg["path"] else None)
    prefixes = tuple(config["rings"])
    try:
        blueprint = None
        if config["blueprint"] and spec.kind != "off":
            from hil.telemetry.dashboard import build_blueprint

            blueprint = build_blueprint(prefixes)
        sink = open_sink(spec, save_path=Path(config["save_path"]), recording_id=config["recording_id"],
                         blueprint=blueprint)
        frames = None
        if config["can_log"] is not None:
            log = config["can_log"]
            frames = _FrameDrain(Ring.attach(log["ring"], CAN_FRAME.size, caps["frame"]), Path(log["path"]), log["channel"])
    except Exception as exc:  # noqa: BLE001 - the parent says it did not start, with this reason
        print(json.dumps({"error": f"{type(exc).__name__}: {exc}"}), file=status_out, flush=True)
        return 2
    drains, recorders = {}, {}
    for prefix, (controller, plant) in config["rings"].items():
        if sink is not None:
            recorders[prefix] = TelemetryRecorder(sink.stream, prefix, batch_period_s=1e9, max_backlog_rows=1 << 30)
        drains[prefix] = _Drain(recorders.get(prefix), Ring.attach(controller, CONTROLLER_ROW.size, caps["controller"]),
                                Ring.attach(plant, PLANT_ROW.size, caps["plant"]))
    messages = Ring.attach(config["messages"], MESSAGE_BYTES, caps["message"])
    print(json.dumps({"save_path": str(sink.save_path) if sink is not None and sink.save_path else None,
                      "recording_id": sink.stream.get_recording_id() if sink is not None else None}),
          file=status_out, flush=True)
    parent = config["parent_pid"]
    next_s = time.monotonic()
    while True:
        finishing = stop.is_set() or os.getppid() != parent or (
            all(d.closed() for d in drains.values()) and (frames is None or frames.closed()) and messages.closing())
        if sink is not None:
            _messages(messages, recorders)
            taken = {p: d.take() for p, d in drains.items()}
            for rec in recorders.values():
                rec.ship_pending()
            sink.stream.flush(timeout_sec=_FLUSH_TIMEOUT_S)
            for p, d in drains.items():
                d.shipped(*taken[p])
        else:
            messages.set_consumed(messages.written(messages.consumed()))
        if frames is not None:
            frames.write()
        if finishing:
            break
        next_s += BATCH_PERIOD_S
        stop.wait(max(0.0, next_s - time.monotonic()))
    for rec in recorders.values():
        rec.close()
    if sink is not None:
        sink.close()
    if frames is not None:
        frames.stop()
    print(json.dumps({
        "prefixes": {p: {k: v for k, v in r.stats().items() if k in ("batches_sent", "ship_cpu_s", "ship_errors",
                                                                     "last_ship_error")}
                     for p, r in recorders.items()},
        "frames_rx": frames.rx if frames else 0, "frames_tx": frames.tx if frames else 0,
        "write_error": frames.write_error if frames else ""}), file=status_out, flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point: CONFIG as the one argument; the status lines go to the original stdout, anything else
    printed (viewer messages) to stderr."""
    argv = sys.argv[1:] if argv is None else argv
    status_out = os.fdopen(os.dup(sys.stdout.fileno()), "w")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())
    return run(json.loads(argv[0]), status_out)


if __name__ == "__main__":
    sys.exit(main())
