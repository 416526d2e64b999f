"""Sink specs, fallbacks, backlog accounting, prefixes and the signal table of the telemetry layer."""

from __future__ import annotations

import io
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from hil.telemetry import signals as sig
from hil.errors import ConfigError
from hil.telemetry.recording import read_rrd
from hil.telemetry.sink import (
    DEFAULT_CONNECT_URL, SinkSpec, free_port, open_sink, parse_sink_spec, viewer_env,
)
from hil.telemetry.recorder import TelemetryRecorder
from tests.support.telemetry_fakes import TS, FakeSignals

DOCS = Path(__file__).resolve().parents[3] / "docs" / "telemetry.md"


@pytest.mark.parametrize(
    ("text", "spec"),
    [
        ("spawn", SinkSpec("spawn")),
        ("serve", SinkSpec("serve")),
        ("off", SinkSpec("off")),
        ("save", SinkSpec("save")),
        ("save=out/run.rrd", SinkSpec("save", path=Path("out/run.rrd"))),
        ("connect", SinkSpec("connect", url=DEFAULT_CONNECT_URL)),
        ("connect=rerun+http://10.0.0.2:9877/proxy", SinkSpec("connect", url="rerun+http://10.0.0.2:9877/proxy")),
    ],
)
def test_parse_sink_spec(text, spec, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").mkdir()  # a recording's directory must exist (tests/hil/commands/test_accepted_though_wrong.py)
    assert parse_sink_spec(text) == spec


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("viewer", "unknown sink 'viewer'"),
        ("save=run.csv", "does not end in .rrd"),
        ("connect=http://127.0.0.1:9876/proxy", "bad viewer URL"),
        ("connect=rerun+http://127.0.0.1:9876/", "bad viewer URL"),
        ("serve=8080", "takes no value"),
    ],
)
def test_bad_sink_spec_names_the_option(text, problem):
    with pytest.raises(ConfigError) as info:
        parse_sink_spec(text)
    assert info.value.key == "--rerun"
    assert problem in str(info.value)


def test_off_opens_nothing():
    assert open_sink(SinkSpec("off")) is None


def test_viewer_processes_run_with_analytics_off():
    env = viewer_env()
    assert env["CI"] == "1"  # Rerun's analytics pipeline: "Analytics disabled on CI"
    assert Path(env["XDG_RUNTIME_DIR"]).is_dir()


def _record(rec: TelemetryRecorder, n: int) -> None:
    fake = FakeSignals()
    for k in range(n):
        fake.update(k)
        rec.record_controller(k * TS, fake.snapshot())


def _rows(path: Path, prefix: str, name: str = "omega_m") -> int:
    return len(read_rrd(path).series[sig.entity_path(prefix, sig.signal(name).path)][0])


def test_unreachable_viewer_falls_back_to_the_file(tmp_path):
    url = f"rerun+http://127.0.0.1:{free_port()}/proxy"
    out = io.StringIO()
    sink = open_sink(parse_sink_spec(f"connect={url}"), save_path=tmp_path / "run.rrd", out=out)
    assert sink.kind == "save" and sink.save_path == tmp_path / "run.rrd"
    assert f"no Rerun viewer is listening at {url}" in out.getvalue()
    assert "recording to" in out.getvalue()
    with TelemetryRecorder(sink.stream) as rec:
        _record(rec, 120)
    sink.close()
    assert _rows(tmp_path / "run.rrd", "") == 120


def test_spawn_without_display_falls_back_to_the_file(tmp_path, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = io.StringIO()
    sink = open_sink(SinkSpec("spawn"), save_path=tmp_path / "spawn.rrd", out=out)
    assert "no display" in out.getvalue()
    assert sink.kind == "save"
    with TelemetryRecorder(sink.stream) as rec:
        _record(rec, 10)
    sink.close()
    assert _rows(tmp_path / "spawn.rrd", "") == 10


def test_backlog_overflow_is_counted_not_grown(tmp_path):
    sink = open_sink(SinkSpec("save", path=tmp_path / "b.rrd"))
    rec = TelemetryRecorder(sink.stream, batch_period_s=3600.0, max_backlog_rows=10)
    _record(rec, 25)
    assert rec.stats()["rows_dropped"] == 15
    rec.close()
    sink.close()
    assert rec.stats()["rows_shipped"] == 10
    assert _rows(tmp_path / "b.rrd", "") == 10


def test_a_malformed_row_is_counted_and_shipping_goes_on(tmp_path):
    sink = open_sink(SinkSpec("save", path=tmp_path / "m.rrd"))
    rec = TelemetryRecorder(sink.stream, batch_period_s=3600.0)
    rec.record_plant(0.0, (1.0, 2.0))  # PLANT rows have 6 values
    rec.ship_pending()
    _record(rec, 4)
    rec.close()
    sink.close()
    stats = rec.stats()
    assert stats["rows_dropped"] == 1 and stats["ship_errors"] == 1
    assert "ValueError" in stats["last_ship_error"]
    assert stats["rows_shipped"] == 4 and _rows(tmp_path / "m.rrd", "") == 4


def test_close_is_idempotent_and_ships_rows_recorded_after_the_last_batch(tmp_path):
    sink = open_sink(SinkSpec("save", path=tmp_path / "c.rrd"))
    rec = TelemetryRecorder(sink.stream, batch_period_s=3600.0)
    _record(rec, 7)
    rec.close()
    rec.close()
    sink.close()
    sink.close()
    assert _rows(tmp_path / "c.rrd", "") == 7


def test_two_prefixes_side_by_side_in_one_recording(tmp_path):
    sink = open_sink(SinkSpec("save", path=tmp_path / "cmp.rrd"))
    with TelemetryRecorder(sink.stream, prefix="backstepping") as a, TelemetryRecorder(sink.stream, prefix="cascade-pi") as b:
        _record(a, 50)
        _record(b, 30)
    sink.close()
    rec = read_rrd(tmp_path / "cmp.rrd")
    assert len(rec.run("backstepping")["omega_m"][0]) == 50
    assert len(rec.run("cascade-pi")["omega_m"][0]) == 30
    np.testing.assert_array_equal(rec.run("backstepping")["omega_m"][1][:30], rec.run("cascade-pi")["omega_m"][1])


def test_loop_and_bus_groups_only_where_given(tmp_path):
    sink = open_sink(SinkSpec("save", path=tmp_path / "lb.rrd"))
    fake = FakeSignals()
    with TelemetryRecorder(sink.stream) as rec:
        for k in range(20):
            fake.update(k)
            rec.record_controller(k * TS, fake.snapshot(), loop=(0.0, 1e-5, 0.0) if k % 2 else None)
    sink.close()
    run = read_rrd(tmp_path / "lb.rrd").run()
    assert len(run["omega_m"][0]) == 20
    np.testing.assert_allclose(run["compute_s"][0], np.arange(1, 20, 2) * TS, atol=1e-9)
    assert "bus_load" not in run


def test_a_controller_row_of_the_wrong_length_is_refused_naming_the_signals(tmp_path):
    sink = open_sink(SinkSpec("save", path=tmp_path / "o.rrd"))
    fake = FakeSignals()
    with TelemetryRecorder(sink.stream) as rec:
        with pytest.raises(ValueError, match=r"has 23 values \(omega_m_ref, .*d_hat_2\), got 20.*snapshot"):
            rec.record_controller(0.0, fake.snapshot()[:20])
        for k in range(5):
            fake.update(k)
            rec.record_controller(k * TS, fake.snapshot())
    sink.close()
    run = read_rrd(tmp_path / "o.rrd").run()
    assert len(run["u_max"][0]) == 5 and len(run["d_hat_2"][0]) == 5


def test_snapshot_order_is_the_recorders_signal_order():
    from controllers.signals import ALL_SIGNAL_NAMES, FocSignals

    assert tuple(s.name for s in sig.CONTROLLER + sig.OBSERVER) == ALL_SIGNAL_NAMES
    signals = FocSignals()
    for i, name in enumerate(ALL_SIGNAL_NAMES):
        setattr(signals, name, float(i))
    assert signals.snapshot() == tuple(float(i) for i in range(len(ALL_SIGNAL_NAMES)))


@pytest.mark.parametrize("names", [(), ("omega", "1x"), ("class",), ("a; import os",)])
def test_attribute_reader_takes_identifiers_only(names):
    from controllers.signals import attribute_reader

    with pytest.raises(ValueError, match="attribute names"):
        attribute_reader(names)


def test_signal_table_is_unique_and_complete():
    paths = [s.path for s in sig.TIME_SERIES]
    names = [s.name for s in sig.TIME_SERIES]
    assert len(set(paths)) == len(paths) and len(set(names)) == len(names)
    for panel in sig.PANELS:
        for name in panel.names:
            sig.signal(name)
    with pytest.raises(KeyError, match="unknown telemetry signal 'omega'"):
        sig.signal("omega")


def test_docs_table_is_the_generated_one():
    assert sig.markdown_table() in DOCS.read_text(encoding="utf-8")


def test_cost_benchmark_prints_its_keys():
    bench = Path(__file__).resolve().parents[3] / "bench" / "telemetry_cost.py"
    out = subprocess.run([sys.executable, str(bench), "--seconds", "0.2"], check=True, capture_output=True,
                         text=True, timeout=120).stdout
    result = json.loads(out)
    assert {"tick_us_off", "tick_us_on", "rows_dropped"} <= set(result)
    assert result["rows_dropped"] == 0
    assert result["rows_shipped"] == result["rows_recorded"] > 0


def test_viewer_that_exits_at_start_up_falls_back_to_the_file(tmp_path, monkeypatch):
    monkeypatch.setenv("DISPLAY", ":97")  # no X server there: the native viewer cannot open a window
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = io.StringIO()
    sink = open_sink(SinkSpec("spawn"), save_path=tmp_path / "nowin.rrd", out=out)
    assert sink.kind == "save", out.getvalue()
    assert "--rerun spawn: the rerun viewer" in out.getvalue()
    with TelemetryRecorder(sink.stream) as rec:
        _record(rec, 3)
    sink.close()
    assert _rows(tmp_path / "nowin.rrd", "") == 3
