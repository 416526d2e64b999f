"""The example plug-in package (examples/pmsm-bench-example-law, installed by .ci/setup) in every mode, by
name, its gains from the scenario, without a line of the bench changed: simulate, up in lockstep and in
real time over the embedded virtual bus, replay of its CAN log, a campaign; its name and version in every
report, the wire's PLUGIN code in its CTRL_STATUS; a plug-in that answers NaN is latched in FAULT."""

from __future__ import annotations

import json
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from drivers.protocol import Codec, ControllerKind, Msg
from hil.commands import status
from hil.commands.main import main
from hil.config.scenario import load_scenario
from hil.engine.replay import read_can_log
from hil.engine.sil import run_sil

ROOT = Path(__file__).resolve().parents[3]
SPEED_STEP = "scenarios/speed-step.toml"
EXAMPLE = "active-damping-pi"
#: its controller_info at its default gains: who it is, no blocks declared (optional), every gain after defaults
INFO = {"name": EXAMPLE, "version": "0.1.0", "origin": "entry point", "source": "pmsm-bench-example-law",
        "api_version": 1, "wire_kind": "PLUGIN", "blocks": None,
        "gains": {"speed_bandwidth": 40.0, "current_bandwidth": 300.0, "delay_samples": 1}}


@pytest.fixture(scope="module", autouse=True)
def example_installed():
    assert metadata.version("pmsm-bench-example-law") == INFO["version"], (
        "install the example plug-in: .venv/bin/pip install -e examples/pmsm-bench-example-law (.ci/setup does it)")


def _report(out: Path) -> dict:
    return json.loads((out / "report.json").read_text())


def test_simulate_runs_the_plug_in_by_name_with_a_gain_from_set(tmp_path, capsys):
    out = tmp_path / "sim"
    code = main(["simulate", SPEED_STEP, "--controller", EXAMPLE, "--set", "controller.active_damping_pi.speed_bandwidth=50",
                 "--rerun", "off", "--no-progress", "--json", "--out", str(out)])
    report = _report(out)
    assert code == status.PASSED and report["verdict"] == "PASS"
    assert report["controller_info"] == {**INFO, "gains": {**INFO["gains"], "speed_bandwidth": 50.0}}
    assert report["final_abs_speed_error_vs_ref_true"] < 0.5 and report["overshoot"] < 1.0  # active damping: no overshoot
    slower = run_sil(load_scenario(SPEED_STEP, {"controller.active_damping_pi.speed_bandwidth": 20}), EXAMPLE)
    assert slower.metrics["settling_time"] > report["settling_time"]  # the gain from --set took effect


def test_an_unknown_controller_option_exits_2_saying_what_is_known(tmp_path, capsys):
    code = main(["simulate", SPEED_STEP, "--controller", "active-damping-py", "--rerun", "off", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == status.BAD_INPUT and "--controller" in err and "did you mean 'active-damping-pi'" in err


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("plugin-up")
    code = main(["up", SPEED_STEP, "--controller", EXAMPLE, "--bus", "virtual:plugin-up", "--rerun", "off",
                 "--no-progress", "--json", "--out", str(out), "--can-log", "--duration", "1.5"])
    return code, out, _report(out)


def test_up_lockstep_runs_the_plug_in_and_its_status_carries_the_plugin_code(lockstep_run):
    code, out, report = lockstep_run
    assert code == status.PASSED and report["verdict"] == "PASS", report.get("failures")
    assert report["controller"] == EXAMPLE and report["controller_info"] == INFO and report["faults"] == []
    codec = Codec(1)
    pages = [codec.decode(Msg.CTRL_STATUS, f.data) for f in read_can_log(out / "bus.blf") if f.msg is Msg.CTRL_STATUS]
    kinds = {p["controller"] for p in pages if "controller" in p}
    assert kinds == {int(ControllerKind.PLUGIN)}


def test_replay_of_the_plug_ins_log_agrees_bit_for_bit(lockstep_run, capsys):
    _, out, _ = lockstep_run
    capsys.readouterr()
    code = main(["replay", str(out / "bus.blf"), "--json", "--no-figure"])
    summary = json.loads(capsys.readouterr().out)
    assert code == status.PASSED and summary["bit_exact"] and summary["controller_info"] == INFO


def test_up_in_real_time_runs_the_plug_in(tmp_path):
    out = tmp_path / "rt"
    proc = subprocess.run([sys.executable, "-m", "hil", "up", SPEED_STEP, "--controller", EXAMPLE, "--mode", "realtime",
                           "--duration", "1.5", "--bus", "virtual:plugin-rt", "--rerun", "off", "--no-progress", "--json",
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=300)
    report = json.loads(proc.stdout)
    assert report["mode"] == "realtime" and report["controller_info"] == INFO, proc.stderr
    assert report["faults"] == [] and report["ticks"] == 1500 and report["final_abs_speed_error"] < 0.5


def test_a_campaign_runs_the_plug_in_beside_a_built_in_and_names_both(tmp_path):
    campaign = tmp_path / "plugin.toml"
    campaign.write_text(f'[campaign]\nscenario = "{ROOT / SPEED_STEP}"\n[set]\n"run.duration" = 1.5\n'
                        f'[grid]\n"run.controller" = ["cascade-pi", "{EXAMPLE}"]\n'
                        '"controller.active_damping_pi.speed_bandwidth" = [30.0, 50.0]\n')
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "hil", "campaign", str(campaign), "--out", str(out), "--workers", "1",
                           "--no-progress"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    import pyarrow.parquet as pq

    rows = pq.read_table(out / "results.parquet").to_pylist()
    plug = [r for r in rows if r["run.controller"] == EXAMPLE]
    assert len(plug) == 2 and all(r["status"] == "ok" for r in rows)
    assert plug[0]["rmse_speed_vs_ref_true"] != plug[1]["rmse_speed_vs_ref_true"]  # its gain is a grid axis like any other
    text = (out / "report.md").read_text()
    assert f"{EXAMPLE} 0.1.0 (entry point pmsm-bench-example-law, wire PLUGIN)" in text
    assert "cascade-pi" in text and "(built-in pmsm-bench, wire CASCADE_PI)" in text


def test_a_plug_in_answering_nan_is_latched_in_fault_with_zero_volts():
    scenario = load_scenario(SPEED_STEP, {"run.controller": "tests.support.plugin_laws:NanAfter", "run.duration": 0.5})
    result = run_sil(scenario)
    assert len(result.metrics["faults"]) == 1 and "u_alpha = nan" in result.metrics["faults"][0]
    assert len(result.traces["t"]) == 99  # rows recorded before the 100th step's NaN


def test_select_controller_plugin_selects_the_scenarios_plug_in_and_status_reports_it():
    import can

    from drivers.protocol import Command
    from hil.engine.controller_node import ControllerNode

    bus = can.Bus(interface="virtual", channel="plugin-select")
    try:
        scenario = load_scenario(SPEED_STEP, {"run.controller": EXAMPLE})
        node = ControllerNode(bus, Codec(1), scenario, controller="cascade-pi")
        assert node.status_values()["controller"] == int(ControllerKind.CASCADE_PI)
        node.command({"command": int(Command.SELECT_CONTROLLER), "controller": int(ControllerKind.PLUGIN)})
        assert node.task.controller_name == EXAMPLE and node.status_values()["controller"] == int(ControllerKind.PLUGIN)
        node.command({"command": int(Command.SELECT_CONTROLLER), "controller": int(ControllerKind.BACKSTEPPING)})
        assert node.task.controller_name == "backstepping"
        built_in = ControllerNode(bus, Codec(1), load_scenario(SPEED_STEP))
        built_in.command({"command": int(Command.SELECT_CONTROLLER), "controller": int(ControllerKind.PLUGIN)})
        assert built_in.task.controller_name == "backstepping"  # no plug-in in that scenario: ignored
    finally:
        bus.shutdown()
