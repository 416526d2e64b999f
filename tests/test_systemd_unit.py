"""deploy/pmsm-bench-controller.service: least privilege as docs/bench.md states it (a dedicated user, only
CAP_NET_ADMIN and CAP_SYS_NICE, no new privileges, the file system read-only but for the --out folder),
systemd itself finds nothing to complain about, and the unit docs/bench.md shows is this file."""

from __future__ import annotations

import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from hil.commands.main import build_parser

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "deploy" / "pmsm-bench-controller.service"
INSTALL = "/opt/pmsm-bench"


def parse_unit(text: str) -> dict[str, dict[str, list[str]]]:
    """section -> key -> values in order (systemd keys may repeat); comments and blank lines dropped."""
    sections: dict[str, dict[str, list[str]]] = {}
    current = None
    for number, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith(("#", ";")):
            continue
        if line.startswith("[") and line.endswith("]"):
            current = sections.setdefault(line[1:-1], {})
            continue
        assert current is not None and "=" in line, f"line {number}: {line!r} is no key=value in a section"
        key, value = line.split("=", 1)
        current.setdefault(key.strip(), []).append(value.strip())
    return sections


@pytest.fixture(scope="module")
def service() -> dict[str, list[str]]:
    return parse_unit(UNIT.read_text())["Service"]


def one(service: dict[str, list[str]], key: str) -> str:
    (value,) = service[key]
    return value


def test_it_runs_as_a_dedicated_user_with_only_the_two_capabilities(service):
    assert one(service, "User") == one(service, "Group") == "pmsm-bench"
    for key in ("AmbientCapabilities", "CapabilityBoundingSet"):
        assert set(one(service, key).split()) == {"CAP_NET_ADMIN", "CAP_SYS_NICE"}, key
    assert one(service, "NoNewPrivileges") == "yes" and one(service, "RestrictSUIDSGID") == "yes"
    # no command escapes the user: '+' / '!' / '!!' run an Exec line with full privileges
    for key in ("ExecStartPre", "ExecStart", "ExecStartPost", "ExecStop", "ExecStopPost", "ExecReload"):
        for command in service.get(key, []):
            assert not command.lstrip("-@:").startswith(("+", "!")), command
    assert "RestrictRealtime" not in service  # SCHED_FIFO is what CAP_SYS_NICE is for


def test_the_file_system_is_read_only_but_for_the_out_folder(service):
    assert one(service, "ProtectSystem") == "strict"
    assert one(service, "ProtectHome") == "yes" and one(service, "PrivateTmp") == "yes"
    state = f"/var/lib/{one(service, 'StateDirectory')}"
    assert "ReadWritePaths" not in service  # the state directory is the only writable place
    argv = shlex.split(one(service, "ExecStart"))
    assert argv[argv.index("--out") + 1] == state
    assert one(service, "Environment") == f"HOME={state}"  # rerun's config (analytics off) lives there


def test_the_daemon_command_line_parses(service):
    argv = shlex.split(one(service, "ExecStart"))
    assert argv[0] == f"{INSTALL}/.venv/bin/pmsm-bench"
    args = build_parser(argv[1:2]).parse_args(argv[1:])
    assert args.forever and args.stop_on_fault and args.bus == "socketcan:can0@1000000"
    assert one(service, "RestartPreventExitStatus") == "3"  # --stop-on-fault's FAULT: the latch holds


def test_docs_show_this_unit():
    text = (ROOT / "docs" / "bench.md").read_text()
    block = text.split("## The controller daemon on a bench PC (systemd)", 1)[1].split("```ini\n", 1)[1]
    assert block.split("```", 1)[0] == UNIT.read_text()


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="systemd-analyze is not installed")
def test_systemd_analyze_verify_finds_nothing(tmp_path):
    # verify also checks that every Exec binary exists: the install tree is mapped to stand-ins
    install = tmp_path / "opt"
    (install / ".venv" / "bin").mkdir(parents=True)
    for name in ("pmsm-bench", "rerun"):
        (install / ".venv" / "bin" / name).symlink_to(shutil.which("true"))
    unit = tmp_path / UNIT.name
    unit.write_text(UNIT.read_text().replace(INSTALL, str(install)))
    proc = subprocess.run(["systemd-analyze", "verify", "--man=no", str(unit)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0 and proc.stdout == proc.stderr == "", proc.stdout + proc.stderr
    # and it would say so: an unknown or mistyped setting is reported
    unit.write_text(unit.read_text().replace("ProtectSystem=strict", "ProtectSystem=strickt"))
    proc = subprocess.run(["systemd-analyze", "verify", "--man=no", str(unit)], capture_output=True, text=True,
                          timeout=60)
    assert "ignoring: strickt" in proc.stderr
