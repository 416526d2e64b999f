"""`pmsm-bench scenarios list | show NAME | copy [--to DIR]`: the built-in scenarios and campaigns of this copy.

An installed copy carries them (hil/scenarios, hil/campaigns); `copy` puts them into DIR/scenarios/ and
DIR/campaigns/ (default DIR: the working directory), keeping the campaigns' relative references to their
scenarios, and refuses (exit 2, nothing copied) when any of the files already exists there.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from hil.commands import status
from hil.config.files import builtin_campaigns, builtin_scenarios
from hil.errors import ConfigError


def add_scenarios_arguments(p: argparse.ArgumentParser) -> None:
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    actions.add_parser("list", help="the built-in scenarios and campaigns, a line each")
    show = actions.add_parser("show", help="print one built-in scenario or campaign")
    show.add_argument("name", help="its name, e.g. speed-step or quick")
    copy = actions.add_parser("copy", help="copy all of them into DIR/scenarios/ and DIR/campaigns/")
    copy.add_argument("--to", default=".", metavar="DIR", help="where to (default: the working directory)")


def summary_of(path: Path) -> str:
    """The first comment line of a TOML file, without its '#'."""
    for line in path.read_text(encoding="utf-8-sig").splitlines():
        if line.startswith("#"):
            return line.lstrip("#").strip()
        if line.strip():
            break
    return ""


def builtins() -> dict[str, tuple[str, Path]]:
    """name → (kind, file) of every built-in scenario and campaign."""
    return {**{n: ("scenario", p) for n, p in builtin_scenarios().items()},
            **{n: ("campaign", p) for n, p in builtin_campaigns().items()}}


def run_scenarios(args: argparse.Namespace) -> int:
    known = builtins()
    if args.action == "list":
        width = max((len(n) for n in known), default=0)
        for name, (kind, path) in known.items():
            print(f"{name:<{width}}  {kind:<8}  {summary_of(path)}")
        return status.PASSED
    if args.action == "show":
        if args.name not in known:
            raise ConfigError("NAME", f"no built-in scenario or campaign {args.name!r}", f"known: {', '.join(known)}")
        sys.stdout.write(known[args.name][1].read_text(encoding="utf-8-sig"))
        return status.PASSED
    return _copy(known, Path(args.to))


def _copy(known: dict[str, tuple[str, Path]], to: Path) -> int:
    targets = {path: to / f"{kind}s" / path.name for kind, path in known.values()}
    taken = [str(t) for t in targets.values() if t.exists()]
    if taken:
        raise ConfigError("--to", f"{taken[0]} exists ({len(taken)} of the {len(targets)} files do)",
                          "copy into an empty folder (--to DIR), or remove them first")
    for source, target in targets.items():
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, target)
    print(f"copied {len(targets)} files into {to / 'scenarios'} and {to / 'campaigns'}")
    return status.PASSED
