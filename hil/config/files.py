"""Finding and reading configuration files: a path, or the name of a scenario shipped with the package.

Built-in scenarios are the files of the checkout's ``scenarios/`` (the package carries them as
``hil/scenarios/*.toml``), so ``pmsm-bench up speed-step`` works in a pip-installed copy too.
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from hil.errors import ConfigError

SCENARIO_SUFFIX = ".toml"


def builtin_scenarios() -> dict[str, Path]:
    """name → file of every scenario shipped with the package (e.g. ``speed-step``)."""
    return _builtin("scenarios")


def builtin_campaigns() -> dict[str, Path]:
    """name → file of every campaign shipped with the package (e.g. ``quick``; goals.toml is the scoreboard's)."""
    return {name: path for name, path in _builtin("campaigns").items() if name != "goals"}


def _builtin(kind: str) -> dict[str, Path]:
    folder = Path(str(resources.files("hil") / kind))
    return {p.stem: p for p in sorted(folder.glob(f"*{SCENARIO_SUFFIX}"))} if folder.is_dir() else {}


def scenario_path(text: str | Path) -> Path:
    """The scenario file `text` names: an existing file, else a built-in scenario's name; ConfigError otherwise."""
    return _named_file(text, builtin_scenarios(), "SCENARIO", "a scenario file (e.g. scenarios/speed-step.toml)")


def campaign_path(text: str | Path) -> Path:
    """The campaign file `text` names: an existing file, else a built-in campaign's name; ConfigError otherwise."""
    return _named_file(text, builtin_campaigns(), "CAMPAIGN", "a campaign file (e.g. campaigns/quick.toml)")


def _named_file(text: str | Path, builtin: dict[str, Path], key: str, example: str) -> Path:
    path = Path(text)
    if path.is_file():
        return path
    if path.suffix == "" and len(path.parts) == 1 and str(text) in builtin:
        return builtin[str(text)]
    known = ", ".join(builtin) or "none in this installation"
    raise ConfigError(key, f"no such file: {path}", f"pass {example} or a built-in name: {known}")


def read_toml(path: Path) -> dict[str, Any]:
    """The TOML document in `path`; ConfigError naming the file for unreadable, non-UTF-8 or invalid TOML."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ConfigError(str(path), f"cannot be read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")  # a byte-order mark (as some Windows editors write one) is no statement
    except UnicodeDecodeError as exc:
        raise ConfigError(str(path), f"is not UTF-8 text (byte {exc.start}: {raw[exc.start:exc.start + 1]!r})",
                          "TOML files are UTF-8; save it as UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), f"not valid TOML: {exc}") from None
    except RecursionError:  # e.g. 100 000 nested arrays: tomllib recurses once per level
        raise ConfigError(str(path), "not a scenario: arrays or tables nested too deeply to read",
                          "a scenario nests tables a few levels deep") from None
