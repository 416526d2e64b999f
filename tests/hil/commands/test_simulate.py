"""`pmsm-bench simulate`: a controller that fails offline ends as a FAULT verdict, never as a traceback."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def test_a_controller_fault_exits_3_with_a_fault_verdict_and_no_traceback(tmp_path):
    """k1 = 1e12 passes the loader (a positive gain) and drives the backstepping law to NaN at 0.136 s."""
    scenario = tmp_path / "k1.toml"
    text = (ROOT / "scenarios/speed-step.toml").read_text()
    scenario.write_text(text.replace("[machine]", "[controller.backstepping]\nk1 = 1e12\n\n[machine]", 1))
    proc = subprocess.run([sys.executable, "-m", "hil", "simulate", str(scenario), "--json", "--rerun", "off",
                           "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 3, proc.stderr
    assert "Traceback" not in proc.stderr
    report = json.loads(proc.stdout)
    assert report["passed"] is False
    fault, *after = report["faults"]
    assert fault.startswith("t=0.1360 s: controller fault: u_alpha = nan is not finite")
    # the inverter then goes to its safe state (pulse inhibit): the motor coasts, and the scenario's
    # active 14-N·m load from 1 s on drives it backwards to the over-speed trip — physics, reported too
    assert after == ["plant trip: over_speed"]
    assert json.loads((tmp_path / "out" / "report.json").read_text())["faults"] == report["faults"]
