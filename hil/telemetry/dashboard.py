"""The default Rerun dashboard (blueprint) sent with every recording.

Two tabs over the same panels (hil.telemetry.signals.PANELS): "Live" shows the last `live_window_s`
seconds before the time cursor on `bench_time` (what an engineer watches while tuning), "Full run"
shows the whole run.  A third tab holds the text events and the machine-data table.  With several
prefixes (a `--compare` run) every panel plots each prefix's series side by side.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import rerun.blueprint as rrb

from hil.telemetry import signals as sig
from hil.telemetry.sink import LOOPBACK, ViewerProcess, free_port, loopback_grpc_url

LIVE_TAB = "Live"
FULL_TAB = "Full run"
EVENTS_TAB = "Events and parameters"


def _contents(panel: sig.Panel, prefixes: Sequence[str]) -> list[str]:
    return [f"+ {sig.entity_path(p, sig.signal(name).path)}" for p in prefixes for name in panel.names]


def _panel_views(prefixes: Sequence[str], time_ranges) -> list[rrb.TimeSeriesView]:
    return [
        rrb.TimeSeriesView(
            name=panel.title, origin="/", contents=_contents(panel, prefixes),
            time_ranges=time_ranges, plot_legend=rrb.PlotLegend(corner="LeftTop", visible=True),
        )
        for panel in sig.PANELS
    ]


def live_window(seconds: float) -> rrb.VisibleTimeRange:
    """The sliding window [cursor − seconds, cursor] on bench_time."""
    return rrb.VisibleTimeRange(
        sig.TIMELINE,
        start=rrb.TimeRangeBoundary.cursor_relative(seconds=-seconds),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )


def build_blueprint(prefixes: Sequence[str] = ("",), *, live_window_s: float = 2.0,
                    active_tab: str = LIVE_TAB, grid_columns: int = 3) -> rrb.Blueprint:
    """Dashboard for recorders with these prefixes ('' = root); `active_tab`: LIVE_TAB, FULL_TAB or EVENTS_TAB."""
    prefixes = tuple(prefixes) or ("",)
    text_views = []
    for p in prefixes:
        label = f" ({p})" if p else ""
        text_views.append(rrb.TextLogView(name=f"Events{label}", origin=sig.entity_path(p, sig.EVENTS_PATH)))
        text_views.append(rrb.TextDocumentView(name=f"Machine data{label}",
                                               origin=sig.entity_path(p, sig.PARAMS_TABLE_PATH)))
        text_views.append(rrb.TextDocumentView(name=f"Report{label}", origin=sig.entity_path(p, sig.REPORT_SUMMARY_PATH)))
    tabs = rrb.Tabs(
        rrb.Grid(*_panel_views(prefixes, [live_window(live_window_s)]), grid_columns=grid_columns, name=LIVE_TAB),
        rrb.Grid(*_panel_views(prefixes, None), grid_columns=grid_columns, name=FULL_TAB),
        rrb.Grid(*text_views, grid_columns=2, name=EVENTS_TAB),
        active_tab=(LIVE_TAB, FULL_TAB, EVENTS_TAB).index(active_tab),
    )
    return rrb.Blueprint(
        tabs,
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline=sig.TIMELINE, state="collapsed"),
    )


def render_png(rrd_path: str | Path, png_path: str | Path, *, window_size: str = "1600x1000",
               settle_s: float = 1.0, timeout_s: float = 60.0) -> list[str]:
    """Screenshot of the dashboard of a saved recording, rendered by a headless viewer.

    Returns the names of the views the viewer shows (the blueprint's panels when it was applied).

    The viewer (bound to 127.0.0.1, analytics off) needs a Vulkan adapter; on a machine without a
    GPU that is Mesa's llvmpipe (Debian package `mesa-vulkan-drivers`).
    """
    from rerun.experimental import ViewerClient

    rrd_path, png_path = Path(rrd_path).resolve(), Path(png_path).resolve()
    port = free_port()
    viewer = ViewerProcess(["--headless", "--bind", LOOPBACK, "--port", str(port), "--hide-welcome-screen",
                            "--window-size", window_size], (port,))
    try:
        client = ViewerClient.connect(loopback_grpc_url(port))
        client.open(str(rrd_path))
        deadline = time.monotonic() + timeout_s
        while client.get_state().loading:
            if time.monotonic() > deadline:
                raise TimeoutError(f"the headless viewer did not finish loading {rrd_path} in {timeout_s:.0f} s")
            time.sleep(0.1)
        time.sleep(settle_s)
        png_path.parent.mkdir(parents=True, exist_ok=True)
        client.save_screenshot(str(png_path))
        views = [view.name for view in client.get_state().views]
    finally:
        viewer.stop()
    return views
