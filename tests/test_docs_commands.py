"""Every `pmsm-bench` command line in README.md and docs/*.md names a real subcommand and only flags it has
(a doc that shows a flag the CLI does not take is a doc that lies)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import pytest

from hil.commands.main import COMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: `pmsm-bench SUBCOMMAND rest-of-the-command` in code: a fenced or indented block's line or an inline code span
COMMAND = re.compile(r"(?:\.venv/bin/)?pmsm-bench ([a-z][a-z-]*)([^`\n]*)")
FLAG = re.compile(r"(?<![\w/.-])(--[a-z][a-z0-9-]*)")


def code_of(text: str) -> list[str]:
    """The code in a Markdown text: lines of fenced and 4-space indented blocks, and inline `spans`."""
    code, fenced = [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        if fenced or line.startswith("    "):
            code.append(line)
        else:
            code += re.findall(r"`([^`]+)`", line)
    return code


def commands_in(path: Path) -> list[tuple[str, str, str]]:
    """(line, subcommand, the flags part) of every pmsm-bench command in `path`'s code."""
    found = []
    for line in code_of(path.read_text()):
        for match in COMMAND.finditer(line.split(" # ")[0]):
            found.append((line.strip(), match.group(1), match.group(2)))
    return found


def options_of(subcommand: str) -> set[str]:
    parser = build_parser([subcommand])
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))  # noqa: SLF001
    return set(sub.choices[subcommand]._option_string_actions)  # noqa: SLF001


ALL = [(path.relative_to(ROOT).as_posix(), *cmd) for path in DOCS for cmd in commands_in(path)]


def test_the_docs_show_commands_at_all():
    assert len(ALL) > 40 and {sub for _, _, sub, _ in ALL} >= {"up", "simulate", "campaign", "replay", "export"}


@pytest.mark.parametrize(("doc", "line", "subcommand", "rest"), ALL, ids=[f"{d}:{s}:{i}" for i, (d, _, s, _) in enumerate(ALL)])
def test_every_command_line_parses(doc, line, subcommand, rest):
    assert subcommand in COMMANDS, f"{doc}: `{line}`: no subcommand {subcommand!r} (known: {', '.join(COMMANDS)})"
    known = options_of(subcommand)
    unknown = [flag for flag in FLAG.findall(rest) if flag not in known]
    assert not unknown, f"{doc}: `{line}`: pmsm-bench {subcommand} has no {', '.join(unknown)}"


def test_a_planted_wrong_flag_and_subcommand_are_caught(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("Run `pmsm-bench simulate s.toml --duration 5` or\n\n```sh\npmsm-bench simulat s.toml  # typo\n```\n"
                   "    pmsm-bench up s.toml --bus virtual:x --rerun off\n")
    (_, sim, rest), (_, typo, _), (_, up, up_rest) = commands_in(doc)
    assert sim == "simulate" and FLAG.findall(rest) == ["--duration"] and "--duration" not in options_of("simulate")
    assert typo == "simulat" and typo not in COMMANDS
    assert up == "up" and set(FLAG.findall(up_rest)) <= options_of("up")
