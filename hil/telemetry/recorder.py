"""Telemetry recorder: one cheap call per control tick, a background thread ships batches to Rerun.

Tick side (hot path, bench/telemetry_cost.py): `record_controller(t_s, values, loop, bus)` appends
`(t_s, values, loop, bus)` to a deque, where `values` is the tuple the loop already read for its
trace (`signals.snapshot()`): no attribute reads, no Rerun call, no numpy, no lock.
`deque.append` and `popleft` are atomic under the GIL, so the hand-over between threads loses
nothing.  When the backlog would exceed `max_backlog_rows` (the shipper stalled for a long time)
the row is counted in `rows_dropped` instead of growing memory without bound.

Shipper side: every `batch_period_s` (50 ms, fixed grid) the thread drains the deques, stacks each
group into numpy columns and sends one chunk per entity on the `bench_time` duration timeline
(signal table: `hil.telemetry.signals`).  The Rust part of each send releases the GIL, so a waking control
loop waits at most for the Python part of one entity (≈ 10 µs).  `close()` stops the thread after
a last drain, flushes the stream, and is idempotent; it runs from the context manager, from
atexit, and the bench calls it on SIGTERM.

Several recorders may share one stream with different prefixes (`backstepping`, `cascade-pi`)
so two controllers sit side by side in one recording.
"""

from __future__ import annotations

import atexit
import dataclasses
import time
from collections import deque

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun_bindings import send_arrow_chunk

from drivers.periodic import PeriodicThread
from hil.telemetry import signals as sig

_NS_PER_S = 1e9
_SCALARS = rr.Scalars.descriptor_scalars()


def _duration_column(t_s: np.ndarray) -> rr.TimeColumn:
    """bench_time column from seconds, rounded to whole nanoseconds (no truncation of k·Ts)."""
    return rr.TimeColumn(sig.TIMELINE, duration=np.round(t_s * _NS_PER_S).astype("timedelta64[ns]"))


class TelemetryRecorder:
    """Per-tick recorder bound to one stream (`hil.telemetry.sink.RerunSink.stream`) and a prefix."""

    def __init__(self, stream: rr.RecordingStream, prefix: str = "", *, batch_period_s: float = 0.05,
                 max_backlog_rows: int = 120_000) -> None:
        self.stream = stream
        self._native = stream.to_native()
        self.prefix = prefix.strip("/")
        self.batch_period_s = batch_period_s
        self.max_backlog_rows = max_backlog_rows
        self.rows_shipped = 0
        self.rows_taken = 0
        self.rows_lost = 0
        self.ship_errors = 0
        self.last_ship_error = ""
        self.rows_dropped = 0
        self.batches_sent = 0
        self.ship_cpu_s = 0.0
        self._ctrl_q: deque = deque()
        self._plant_q: deque = deque()
        self._event_q: deque = deque()
        self._ctrl_group = sig.CONTROLLER + sig.OBSERVER
        self._w_1_column = [s.name for s in self._ctrl_group].index("w_1")
        self._paths = {s.name: sig.entity_path(self.prefix, s.path) for s in sig.TIME_SERIES}
        self._styled: set[str] = set()
        self._closed = False
        self._shipper = PeriodicThread(f"telemetry-{self.prefix or 'root'}", batch_period_s, self.ship_pending)
        atexit.register(self.close)

    # ---- tick side -------------------------------------------------------------------------
    def record_controller(self, t_s: float, values: tuple, loop: tuple | None = None,
                          bus: tuple | None = None) -> None:
        """One row: `values` = the controller's `signals.snapshot()` (hil.telemetry.signals CONTROLLER + OBSERVER
        order), optional loop and bus tuples (LOOP, BUS order).

        The first call checks the row's length and replaces this method on the instance by the
        unchecked fast path.
        """
        if len(values) != len(self._ctrl_group):
            raise ValueError(f"record_controller: a controller row has {len(self._ctrl_group)} values "
                             f"({', '.join(s.name for s in self._ctrl_group)}), got {len(values)}; "
                             "pass controller.signals.snapshot()")
        self.record_controller = self._record_controller_bound
        self._record_controller_bound(t_s, values, loop, bus)

    def _record_controller_bound(self, t_s: float, values: tuple, loop: tuple | None = None,
                                 bus: tuple | None = None) -> None:
        q = self._ctrl_q
        if len(q) < self.max_backlog_rows:
            q.append((t_s, values, loop, bus))
        else:
            self.rows_dropped += 1

    def record_plant(self, t_s: float, row: tuple) -> None:
        """One row of plant truth in hil.telemetry.signals.PLANT order."""
        q = self._plant_q
        if len(q) < self.max_backlog_rows:
            q.append((t_s, row))
        else:
            self.rows_dropped += 1

    # ---- occasional ------------------------------------------------------------------------
    def event(self, t_s: float, text: str, level: str = "INFO") -> None:
        """A text event (state change, fault) at bench time t_s; level INFO, WARN or ERROR."""
        self._event_q.append((t_s, text, level))

    def log_parameters(self, kind: str, pars, other=None) -> None:
        """Static machine data of a dataclass under params/<kind>/<field> (kind: 'nominal' or 'true').

        With `other` (the other kind's dataclass) it also writes the markdown table nominal vs true.
        """
        for field in dataclasses.fields(pars):
            value = getattr(pars, field.name)
            if isinstance(value, (int, float)):
                path = sig.entity_path(self.prefix, f"{sig.PARAMS_PATH}/{kind}/{field.name}")
                self.stream.log(path, rr.Scalars(float(value)), static=True)
        if other is not None:
            nominal, true = (pars, other) if kind == "nominal" else (other, pars)
            rows = ["| field | nominal | true | true/nominal |", "|---|---|---|---|"]
            for field in dataclasses.fields(nominal):
                a, b = getattr(nominal, field.name), getattr(true, field.name)
                if not (isinstance(a, (int, float)) and isinstance(b, (int, float))):
                    continue
                ratio = f"{b / a:.4g}" if a else "—"
                rows.append(f"| {field.name} | {a:.6g} | {b:.6g} | {ratio} |")
            self.stream.log(sig.entity_path(self.prefix, sig.PARAMS_TABLE_PATH),
                            rr.TextDocument("\n".join(rows), media_type=rr.MediaType.MARKDOWN), static=True)

    def log_report(self, document: str, scalars: dict[str, float]) -> None:
        """The run's report (hil.results.document): the markdown under report/summary, each number as a static
        scalar under report/metrics/<name>."""
        for name, value in scalars.items():
            self.stream.log(sig.entity_path(self.prefix, f"{sig.REPORT_METRICS_PATH}/{name}"), rr.Scalars(value),
                            static=True)
        self.stream.log(sig.entity_path(self.prefix, sig.REPORT_SUMMARY_PATH),
                        rr.TextDocument(document, media_type=rr.MediaType.MARKDOWN), static=True)

    # ---- shipping --------------------------------------------------------------------------
    def _send(self, name: str, timelines: dict, offsets: pa.Array, values: np.ndarray) -> None:
        """One entity's batch: what `rr.send_columns` sends (a duration index and a list<double>
        Scalars column), handed straight to the SDK binding it wraps, without its per-call
        re-validation (a third of the cost; rerun-sdk is pinned to 0.41)."""
        if name not in self._styled:
            self._styled.add(name)
            s = sig.signal(name)
            label = f"{self.prefix} {s.name} [{s.unit}]" if self.prefix else f"{s.name} [{s.unit}]"
            self.stream.log(self._paths[name], rr.SeriesLines(names=label), static=True)
        scalars = pa.ListArray.from_arrays(offsets, pa.array(values, type=pa.float64()))
        send_arrow_chunk(self._paths[name], timelines=timelines, components={_SCALARS: scalars},
                         recording=self._native)

    def _send_group(self, group: tuple[sig.Signal, ...], t_s: np.ndarray, rows: list) -> None:
        values = np.array(rows, dtype=float).reshape(len(rows), len(group))
        timelines = {sig.TIMELINE: _duration_column(t_s).as_arrow_array()}
        offsets = pa.array(np.arange(len(rows) + 1, dtype=np.int32))  # one scalar per row
        for j, s in enumerate(group):
            self._send(s.name, timelines, offsets, values[:, j])
        if group is self._ctrl_group:
            self._send("-w_1", timelines, offsets, -values[:, self._w_1_column])

    def _ship_controller(self, batch: list) -> None:
        t_s = np.fromiter((r[0] for r in batch), float, len(batch))
        self._send_group(self._ctrl_group, t_s, [r[1] for r in batch])
        for index, group in ((2, sig.LOOP), (3, sig.BUS)):
            keep = [k for k, r in enumerate(batch) if r[index] is not None]
            if keep:
                self._send_group(group, t_s[keep], [batch[k][index] for k in keep])

    def _ship_events(self, batch: list) -> None:
        t_s = np.array([e[0] for e in batch], dtype=float)
        self.stream.send_columns(
            sig.entity_path(self.prefix, sig.EVENTS_PATH), indexes=[_duration_column(t_s)],
            columns=rr.TextLog.columns(text=[e[1] for e in batch], level=[e[2] for e in batch]),
        )

    @staticmethod
    def _drain(q: deque) -> list:
        return [q.popleft() for _ in range(len(q))]

    def ship_pending(self) -> int:
        """Send everything queued so far; returns the number of rows sent (thread-side call).

        A batch that cannot be sent (a malformed row, a sink error) is counted in `rows_lost`
        and `ship_errors` (with the message in `last_ship_error`); shipping goes on.
        """
        cpu0 = time.thread_time()
        ctrl, plant, events = self._drain(self._ctrl_q), self._drain(self._plant_q), self._drain(self._event_q)
        taken = len(ctrl) + len(plant)
        self.rows_taken += taken
        try:
            if ctrl:
                self._ship_controller(ctrl)
            if plant:
                t_s = np.fromiter((r[0] for r in plant), float, len(plant))
                self._send_group(sig.PLANT, t_s, [r[1] for r in plant])
            if events:
                self._ship_events(events)
        except Exception as exc:  # noqa: BLE001 - the shipper must outlive one bad batch
            self.rows_lost += taken
            self.ship_errors += 1
            self.last_ship_error = f"{type(exc).__name__}: {exc}"
            taken = 0
        self.rows_shipped += taken
        if taken or events:
            self.batches_sent += 1
        self.ship_cpu_s += time.thread_time() - cpu0
        return taken

    # ---- end -------------------------------------------------------------------------------
    @property
    def backlog_rows(self) -> int:
        return len(self._ctrl_q) + len(self._plant_q)

    def stats(self) -> dict:
        """Counters for reports (exact after close()): which recorder ("thread": shipped from this process),
        rows recorded/shipped/dropped, batches, shipper CPU s.

        rows_dropped counts rows refused at a full backlog plus rows of batches that failed to send.
        """
        return {"recorder": "thread", "rows_recorded": self.rows_taken + self.backlog_rows, "rows_shipped": self.rows_shipped,
                "rows_dropped": self.rows_dropped + self.rows_lost, "batches_sent": self.batches_sent,
                "ship_cpu_s": self.ship_cpu_s, "ship_errors": self.ship_errors,
                "last_ship_error": self.last_ship_error}

    def close(self) -> None:
        """Ship every queued row, stop the thread, flush the stream. Safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        self._shipper.stop()
        self.ship_pending()
        self.stream.flush(timeout_sec=10.0)
        atexit.unregister(self.close)

    def __enter__(self) -> TelemetryRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
