"""The dashboard blueprint, and a headless render of a short recorded run (issue 6, Done when #2)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from rerun.chunk import RrdReader

from hil.telemetry import signals as sig
from hil.telemetry.dashboard import FULL_TAB, build_blueprint, render_png
from hil.telemetry.sink import SinkSpec, open_sink, viewer_executable
from hil.telemetry.recorder import TelemetryRecorder
from tests.support.telemetry_fakes import TS, FakeSignals, bus_row, loop_row, plant_row

LAVAPIPE_ICDS = [Path("/usr/share/vulkan/icd.d"), Path("/etc/vulkan/icd.d")]


def _vulkan_icd_present() -> bool:
    return any(p.is_dir() and any(p.glob("*.json")) for p in LAVAPIPE_ICDS)


def _recorded_run(path: Path, prefixes=("backstepping", "cascade-pi"), n=3000) -> Path:
    sink = open_sink(SinkSpec("save", path=path), blueprint=build_blueprint(prefixes, active_tab=FULL_TAB))
    for j, prefix in enumerate(prefixes):
        fake = FakeSignals()
        with TelemetryRecorder(sink.stream, prefix=prefix) as rec:
            rec.event(0.0, f"{prefix}: enabled")
            for k in range(n):
                fake.update(k + 50 * j)
                rec.record_controller(k * TS, fake.snapshot(), loop_row(k), bus_row(k))
                rec.record_plant(k * TS, plant_row(k))
    sink.close()
    return path


def test_blueprint_travels_with_the_recording(tmp_path):
    path = _recorded_run(tmp_path / "bp.rrd", n=10)
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) == 1


@pytest.mark.parametrize("tab", ["Live", "Full run", "Events and parameters"])
def test_blueprint_builds_for_every_tab(tab):
    assert build_blueprint(("a", "b"), active_tab=tab) is not None
    with pytest.raises(ValueError):
        build_blueprint(active_tab="Nope")


@pytest.mark.skipif(viewer_executable() is None, reason="the rerun viewer binary of rerun-sdk is not installed")
@pytest.mark.skipif(not _vulkan_icd_present(),
                    reason="no Vulkan driver: install Mesa's llvmpipe (apt-get install mesa-vulkan-drivers)")
def test_headless_dashboard_screenshot_is_not_blank(tmp_path):
    rrd = _recorded_run(tmp_path / "shot.rrd")
    png = tmp_path / "dashboard.png"
    views = render_png(rrd, png, window_size="1600x1000")
    panel_titles = [p.title for p in sig.PANELS]
    assert all(title in views for title in panel_titles), views  # the blueprint was applied
    assert "Report (backstepping)" in views and "Machine data (cascade-pi)" in views, views
    image = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert image.shape == (1000, 1600, 3)
    chroma = image.max(axis=2) - image.min(axis=2)
    # Traces are the only strongly coloured pixels on the dark theme: an empty dashboard measured 0.07 %,
    # this run about 1 %.
    assert (chroma > 60).mean() > 0.004
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 1000
