"""One definition per CLI option (hil.commands.options) and one exit-status table (hil.commands.status)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.protocol import NODE_ID_MAX
from hil.commands import options, status
from hil.commands.main import COMMANDS, build_parser, main
from hil.telemetry.sink import SinkSpec

ROOT = Path(__file__).resolve().parents[3]
#: the positionals (and required options) each command needs before its options parse
POSITIONAL = {"up": ["x.toml"], "simulate": ["x.toml"], "controller": ["x.toml"], "set": ["speed", "1"],
              "paper": ["manipulator"], "campaign": ["x.toml"], "replay": ["bus.blf"], "export": ["run"],
              "judge": ["x.toml"], "scenarios": ["list"], "tune": ["x.toml", "--trials", "1"]}
SHARED = ("bus", "node_id", "json", "out", "rerun", "controller", "duration", "mode")


def parsed_defaults(command: str) -> dict:
    parser = build_parser([command])
    return vars(parser.parse_args([command, *POSITIONAL.get(command, [])]))


def test_each_shared_option_has_one_default_in_every_command():
    seen: dict[str, set] = {name: set() for name in SHARED}
    for command in COMMANDS:
        defaults = parsed_defaults(command)
        for name in SHARED:
            # paper's --duration is the manipulator's simulated time (same check, its own default of 20 s)
            if name in defaults and name != "rerun" and (command, name) != ("paper", "duration"):
                seen[name].add(repr(defaults[name]))
    assert seen["bus"] == {"None"} and seen["node_id"] == {"1"} and seen["json"] == {"False"}
    assert seen["out"] == {"None"} and seen["controller"] == {"None"} and seen["duration"] == {"None"}
    assert seen["mode"] == {"None"}
    # --bus, --node-id and --json reach every bus command
    for command in ("up", "controller", "plant", "set", "enable", "disable", "clear", "status"):
        assert {"bus", "node_id"} <= set(parsed_defaults(command)), command


@pytest.mark.parametrize("command", ["up", "controller", "plant", "status"])
@pytest.mark.parametrize("value", ["-1", str(NODE_ID_MAX + 1), "one"])
def test_node_id_is_range_checked_the_same_everywhere(command, value, capsys):
    argv = [command, *POSITIONAL.get(command, []), "--node-id", value]
    assert main(argv) == status.BAD_INPUT
    assert f"--node-id: must be an integer in 0..{NODE_ID_MAX}" in capsys.readouterr().err


@pytest.mark.parametrize("command", ["up", "plant", "paper"])
@pytest.mark.parametrize("value", ["0", "-2", "nan", "inf", "soon"])
def test_duration_is_checked_the_same_everywhere(command, value, capsys):
    assert main([command, *POSITIONAL.get(command, []), "--duration", value]) == status.BAD_INPUT
    assert "--duration" in capsys.readouterr().err


def test_rerun_argument_parses_and_rejects():
    parser = argparse.ArgumentParser()
    options.add_rerun(parser, default="save")
    assert parser.parse_args([]).rerun == SinkSpec("save")
    assert parser.parse_args(["--rerun", "save=x.rrd"]).rerun == SinkSpec("save", path=Path("x.rrd"))
    with pytest.raises(SystemExit):
        parser.parse_args(["--rerun", "nope"])


def test_exit_statuses_are_distinct_and_documented():
    table = {name: getattr(status, name) for name in ("PASSED", "FAILED", "BAD_INPUT", "FAULT", "NO_ANSWER", "PIPE")}
    assert len(set(table.values())) == len(table)
    assert status.interrupted(2) == 130 and status.interrupted(15) == 143
    assert all(f"| {code}" in status.__doc__ for code in table.values())
    bench_md = (ROOT / "docs" / "bench.md").read_text()
    assert all(f"| {code} " in bench_md for code in table.values())


def test_help_exits_zero_and_a_missing_command_two(capsys):
    assert main(["--help"]) == 0
    assert main([]) == status.BAD_INPUT


@pytest.mark.parametrize("reader", ["head -1", "true"])
def test_a_reader_that_leaves_gets_no_traceback(reader):
    proc = subprocess.run(f"{sys.executable} -m hil paper manipulator --duration 0.5 --jobs 1 | {reader}",
                          shell=True, cwd=ROOT, capture_output=True, text=True, timeout=300,
                          executable="/bin/bash")
    assert "Traceback" not in proc.stderr and "Exception ignored" not in proc.stderr, proc.stderr
    if reader == "head -1":
        assert proc.stdout.split()[:2] == ["k", "xi"]


def test_no_bus_given_follows_one_rule(monkeypatch):
    from drivers import vcan
    from drivers.errors import BusSpecError
    from hil.session.bench import choose_bus

    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    assert choose_bus(None, embedded_fallback=False)[:2] == ("virtual:from-env", True)
    assert choose_bus("socketcan:can7")[:2] == ("socketcan:can7", False)
    monkeypatch.delenv("CAN_INTERFACE")
    monkeypatch.delenv("CAN_CHANNEL")
    monkeypatch.setenv("HOME", "/nonexistent")  # no ~/.canrc
    if vcan.vcan_available("vcan0"):
        assert choose_bus(None, embedded_fallback=False)[0] == "socketcan:vcan0"
    else:
        with pytest.raises(BusSpecError, match="pass --bus"):
            choose_bus(None, embedded_fallback=False)
        spec, embedded, note = choose_bus(None)
        assert embedded and spec.startswith("virtual:") and "embedded fallback" in note
