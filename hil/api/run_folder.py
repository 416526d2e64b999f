"""Open a run folder (`pmsm-bench up / simulate / judge --out`, or hil.simulate(out=…)) from Python.

A RunFolder holds the folder's report.json; the rest is read when asked for: the scenario (the text kept in
scenario.toml with the run's overrides), each controller's per-tick trace (trace.arrows; trace-<controller>.arrows
for a comparison) as Arrow or pandas, the Rerun recording as numpy series, and that recording in Rerun's
notebook viewer.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from hil.api.tables import to_pandas
from hil.errors import BenchError

REPORT = "report.json"
#: what `show` needs beyond the bench (the viewer widget; the bench does not install it)
NOTEBOOK_INSTALL = "pip install 'rerun-sdk[notebook]==0.41.*'"


@dataclass(frozen=True)
class RunFolder:
    """A run folder: `path`, and `report` (its report.json as a dict)."""

    path: Path
    report: dict

    @property
    def controllers(self) -> tuple[str, ...]:
        """The controllers the run ran: one, or a comparison's (`simulate --compare`) in its order."""
        return tuple(run["controller"] for run in self._runs())

    @property
    def scenario(self):
        """The run's hil.config.scenario.Scenario: scenario.toml kept in the folder (else the report's scenario
        path) with the run's overrides, and the run's controller when it was one of the bench's."""
        from hil.config.scenario import load_scenario
        from hil.session.outputs import RUN_SCENARIO

        kept = self.path / RUN_SCENARIO
        source = kept if kept.is_file() else self.report.get("scenario")
        if not source:
            raise BenchError(f"{self.path}: no {RUN_SCENARIO} and no scenario in {REPORT}")
        scenario = load_scenario(source, dict(self.report.get("overrides") or {}), origin=f"{self.path / REPORT} overrides")
        controller = self.report.get("controller")
        if controller is None or (self.report.get("controller_info") or {}).get("origin") == "bus":
            return scenario  # a comparison, or `judge`: the controller answered on the bus
        return scenario.with_controller(controller)

    def trace(self, controller: str | None = None):
        """The per-tick trace of `controller` (needed only for a comparison) as a pyarrow.Table: `t` [s], the
        controller's signals, the plant's truth; a file cut short reads up to its last whole chunk."""
        import pyarrow as pa

        from hil.results.trace import read_trace

        run = self._run(controller)
        path = self.path / run["trace"] if run.get("trace") else None
        if path is None or not path.is_file():
            raise BenchError(f"{self.path}: the run of {run['controller']} left no trace file "
                             f"({run.get('trace') or 'none named in ' + REPORT})")
        return pa.table(read_trace(path))

    def trace_pandas(self, controller: str | None = None):
        """`trace(controller)` as a pandas.DataFrame (needs the extra: pip install 'pmsm-bench[pandas]')."""
        return to_pandas(self.trace(controller))

    def recording(self):
        """The run's Rerun recording (recording.rrd, and plant.rrd where the plant recorded on its own) as a
        hil.telemetry.recording.Recording: numpy time series by entity path; BenchError when it has none."""
        from hil.telemetry.export import run_recordings
        from hil.telemetry.recording import merge_recordings, read_rrd

        paths, _ = run_recordings(self.path)
        return merge_recordings([read_rrd(p) for p in paths])

    def show(self, *, width: int | None = None, height: int | None = None):
        """Show the recording in Rerun's notebook viewer, with the bench's dashboard; returns the displayed
        rerun.notebook.Viewer.  Needs the viewer widget (rerun-notebook): BenchError naming how to install it."""
        import rerun as rr
        import rerun.notebook as rrn
        from rerun.chunk import RrdReader

        from hil.telemetry.dashboard import FULL_TAB, build_blueprint
        from hil.telemetry.export import run_recordings

        if not rrn.HAS_NOTEBOOK:
            raise BenchError(f"showing a recording in a notebook needs Rerun's notebook viewer (rerun-notebook, "
                             f"ipywidgets): {NOTEBOOK_INSTALL}; or open it with `rerun {self.path / 'recording.rrd'}`")
        paths, _ = run_recordings(self.path)
        stream = rr.RecordingStream("pmsm-bench", recording_id=f"{self.path.resolve()}")
        prefixes = self.controllers if "runs" in self.report else ("",)
        viewer = rrn.Viewer(width=width, height=height, recording=stream,
                            blueprint=build_blueprint(prefixes, active_tab=FULL_TAB))
        for path in paths:
            stream.send_chunks(RrdReader(path).stream())
        viewer.display()
        return viewer

    def _runs(self) -> list[dict]:
        return self.report["runs"] if "runs" in self.report else [self.report]

    def _run(self, controller: str | None) -> dict:
        runs = self._runs()
        if controller is None and len(runs) == 1:
            return runs[0]
        for run in runs:
            if run["controller"] == controller:
                return run
        names = ", ".join(run["controller"] for run in runs)
        if controller is None:
            raise BenchError(f"{self.path}: a comparison of {names}; name one: trace(controller=…)")
        raise BenchError(f"{self.path}: no run of {controller!r} here (it ran {names})")


def open_run(folder: str | Path) -> RunFolder:
    """The run folder `folder` (its report.json read); BenchError when it is no run folder."""
    path = Path(folder)
    if not path.is_dir():
        raise BenchError(f"{path}: no such run folder")
    try:
        report = json.loads((path / REPORT).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BenchError(f"{path}: no {REPORT} here — is this a run folder (pmsm-bench up/simulate --out)?") from None
    except (OSError, ValueError) as exc:
        raise BenchError(f"{path / REPORT}: unreadable ({exc})") from None
    return RunFolder(path, report)
