"""`--rerun serve` starts a web viewer that listens on 127.0.0.1 only (checked with `ss -ltnp`)."""

from __future__ import annotations

import io
import os
import re
import shutil
import subprocess

import pytest

from hil.telemetry.recording import read_rrd
from hil.telemetry.sink import SinkSpec, open_sink, viewer_executable
from hil.telemetry.recorder import TelemetryRecorder
from tests.support.telemetry_fakes import TS, FakeSignals

pytestmark = [
    pytest.mark.skipif(shutil.which("ss") is None, reason="`ss` (iproute2) is not installed"),
    pytest.mark.skipif(viewer_executable() is None, reason="the rerun viewer binary of rerun-sdk is not installed"),
]


def _listeners() -> list[tuple[str, int]]:
    """(local address, pid) of every listening TCP socket, from `ss -ltnpH`."""
    out = subprocess.run(["ss", "-ltnpH"], check=True, capture_output=True, text=True).stdout
    rows = []
    for line in out.splitlines():
        fields = line.split()
        for pid in re.findall(r"pid=(\d+)", line):
            rows.append((fields[3], int(pid)))
    return rows


def _descendants(pid: int) -> set[int]:
    out = subprocess.run(["ps", "-e", "-o", "pid=,ppid="], check=True, capture_output=True, text=True).stdout
    children: dict[int, list[int]] = {}
    for line in out.splitlines():
        p, pp = map(int, line.split())
        children.setdefault(pp, []).append(p)
    found, todo = {pid}, [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            found.add(c)
            todo.append(c)
    return found


def test_serve_listens_on_loopback_only_and_streams(tmp_path):
    out = io.StringIO()
    sink = open_sink(SinkSpec("serve"), save_path=tmp_path / "served.rrd", out=out)
    try:
        assert sink.kind == "serve", out.getvalue()
        assert sink.web_url.startswith("http://127.0.0.1:")
        assert sink.web_url in out.getvalue()
        fake = FakeSignals()
        with TelemetryRecorder(sink.stream) as rec:
            for k in range(200):
                fake.update(k)
                rec.record_controller(k * TS, fake.snapshot())
            ours = _descendants(sink.server.pid) | {os.getpid()}
            listening = [addr for addr, pid in _listeners() if pid in ours]
        assert len(listening) >= 2, listening  # gRPC proxy + web viewer HTTP
        assert all(addr.startswith("127.0.0.1:") for addr in listening), listening
    finally:
        sink.close()
    assert sink.server.process.poll() is not None  # the web viewer we started is gone
    assert len(read_rrd(tmp_path / "served.rrd").run()["omega_m"][0]) == 200  # and the tee kept the data
