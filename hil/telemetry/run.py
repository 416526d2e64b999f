"""Telemetry of one bench run: the Rerun sink, one recorder per controller, the dashboard, the figures.

`RunTelemetry(spec, out_dir, prefixes)` opens the `--rerun` sink (a `save` without a path writes
`<out_dir>/recording.rrd`; live sinks also tee into that file), sends the default blueprint, and
gives a TelemetryRecorder per prefix ('' for a single run, the controller names for --compare).
`close()` ships every queued row and flushes the file; it runs on every exit path (context
manager), including SIGINT/SIGTERM, which the commands turn into a normal return. With `--rerun serve`
in an interactive session the web viewer keeps serving after the run until Ctrl-C (it says so).

With `process=True` the sink, the shipping and (given `can_log`) the CAN log's writing happen in a
recorder process fed through shared memory (hil.telemetry.recorder_client): the recorders are
`ShmRecorder`s, `frame_log` is the CAN log's end for drivers.canlog.LoggedBus, and `close()` waits
for that process to finish (a `serve` viewer then ends with the run).
"""

from __future__ import annotations

import signal
import sys
import threading
from pathlib import Path

RECORDING_NAME = "recording.rrd"


class RunTelemetry:
    def __init__(self, spec, out_dir: Path | None, prefixes: tuple[str, ...] = ("",), *,
                 recording_id: str | None = None, blueprint: bool = True, process: bool = False,
                 can_log: tuple[Path, str | int] | None = None) -> None:
        """`spec`: a hil.telemetry.sink.SinkSpec; with kind "off" Rerun is not even imported.
        `recording_id`: join that recording (another process's); `blueprint`: send the dashboard;
        `process`: record from a recorder process, which also writes `can_log` = (path, channel).
        `out_dir` None (a run that writes no folder): no file to save to, for `spec` "off"."""
        self.save_path = out_dir / RECORDING_NAME if out_dir is not None else None
        self.recording_id = recording_id
        self.sink = None
        self.recorders = {}
        self.process = None
        if process and (spec.kind != "off" or can_log is not None):
            from hil.telemetry.recorder_client import RecorderProcess

            self.process = RecorderProcess(spec, save_path=self.save_path, prefixes=prefixes if spec.kind != "off" else (),
                                           recording_id=recording_id, blueprint=blueprint, can_log=can_log)
            self.recording_id = self.process.recording_id
            self.recorders = dict(self.process.recorders)
            return
        if spec.kind == "off":
            return
        from hil.telemetry.dashboard import build_blueprint
        from hil.telemetry.sink import open_sink
        from hil.telemetry.recorder import TelemetryRecorder

        self.sink = open_sink(spec, save_path=self.save_path, recording_id=recording_id,
                              blueprint=build_blueprint(prefixes) if blueprint else None)
        if self.sink is not None:
            self.recording_id = self.sink.stream.get_recording_id()
            self.recorders = {p: TelemetryRecorder(self.sink.stream, p) for p in prefixes}

    @property
    def path(self) -> Path | None:
        """The .rrd file the run is recorded to (None with --rerun off or a live-only sink)."""
        if self.process is not None:
            return self.process.save_path
        if self.sink is None:
            return None
        return self.sink.save_path

    @property
    def frame_log(self):
        """The recorder process's end of the CAN log (hil.telemetry.recorder_client.ShmFrameLog), else None."""
        return self.process.frame_log if self.process is not None else None

    def recorder(self, prefix: str = ""):
        """The hil.telemetry.recorder.TelemetryRecorder of `prefix`, None without telemetry."""
        return self.recorders.get(prefix)

    def log_machine(self, nominal, true) -> None:
        """Static machine data, nominal vs true, under every prefix."""
        for rec in self.recorders.values():
            rec.log_parameters("nominal", nominal, true)
            rec.log_parameters("true", true)

    def log_report(self, document: str, scalars: dict[str, float], prefix: str = "") -> None:
        """The run's report into the recording of `prefix`, before close(): `document` and `scalars` as
        hil.results.document.recorded_report gives them."""
        rec = self.recorders.get(prefix)
        if rec is not None:
            rec.log_report(document, scalars)

    def stats(self) -> dict:
        return {p or "run": rec.stats() for p, rec in self.recorders.items()}

    def close(self) -> None:
        if self.process is not None:
            self.process.close()
            return
        for rec in self.recorders.values():
            rec.close()
        if self.sink is not None:
            if self.sink.kind == "serve" and sys.stdin.isatty() and sys.stderr.isatty():
                self._serve_until_interrupted()
            self.sink.close()

    def _serve_until_interrupted(self) -> None:
        """A `serve` viewer outlives a short run until Ctrl-C (interactive sessions only: a script's run
        ends when the run does), so the person who started it can still open the URL."""
        self.sink.stream.flush(timeout_sec=10.0)
        stop = threading.Event()
        handlers = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
        print(f"pmsm-bench: the run has ended; still serving it at {self.sink.web_url} — Ctrl-C to stop",
              file=sys.stderr, flush=True)
        try:
            while not stop.wait(0.5) and self.sink.server.process.poll() is None:
                pass
        finally:
            for s, handler in handlers.items():
                signal.signal(s, handler)

    def __enter__(self) -> RunTelemetry:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
