"""The example plug-in controller (examples/pmsm-bench-example-law, installed by .ci/setup) over a real
SocketCAN vcan0, the plant emulator a separate process: the same verdict and, to a few LSB of the wire,
the same metrics as offline; CTRL_STATUS carries the PLUGIN code and the report names the plug-in. `up` and
`simulate` run in the test's process (tests/support/cli.py): one Python start less each in the micro-VM."""

from __future__ import annotations

from pathlib import Path

import pytest

from drivers.protocol import Codec, ControllerKind, Msg
from hil.engine.replay import read_can_log
from tests.support.cli import run_json

ROOT = Path(__file__).resolve().parents[2]
BUS = "socketcan:vcan0"
QUIET = ["--rerun", "off", "--no-progress"]
PLUGIN = ["--controller", "active-damping-pi"]

#: vcan tests are marked one way: through the vcan_channel fixture (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("vcan_channel")


def test_the_example_plug_in_passes_speed_step_over_vcan_as_offline(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    code, bus_run, err = run_json(capsys, "up", "scenarios/speed-step.toml", *PLUGIN, "--bus", BUS, *QUIET,
                                  "--out", str(tmp_path / "up"), "--can-log")
    assert code == 0, err
    _, sim, _ = run_json(capsys, "simulate", "scenarios/speed-step.toml", *PLUGIN, "--rerun", "off",
                         "--out", str(tmp_path / "sim"))
    assert bus_run["embedded"] is False and bus_run["ticks"] == 2000 and bus_run["faults"] == []
    assert bus_run["passed"] and sim["passed"]
    assert bus_run["controller_info"] == sim["controller_info"]
    assert bus_run["controller_info"]["wire_kind"] == "PLUGIN" and bus_run["controller_info"]["version"] == "0.1.0"
    for key in ("rmse_speed", "mean_abs_speed_error"):
        assert bus_run[key] == pytest.approx(sim[key], abs=0.02), key
    codec = Codec(1)
    kinds = {codec.decode(Msg.CTRL_STATUS, f.data).get("controller")
             for f in read_can_log(tmp_path / "up" / "bus.blf") if f.msg is Msg.CTRL_STATUS}
    assert int(ControllerKind.PLUGIN) in kinds
