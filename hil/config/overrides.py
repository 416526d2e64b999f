"""Scenario overrides: ``KEY=VALUE`` with a dotted scenario key, applied to the scenario's TOML data.

One mechanism serves `simulate --set`, `up --set` and every campaign axis (hil.campaign), so a
campaign cell re-runs alone as ``pmsm-bench simulate BASE --set KEY=VALUE …`` with the same result.

    KEY    dotted path of bare TOML keys: ``machine.deviation.J``, ``plant.sensors.encoder_counts``
    VALUE  a TOML value: ``1.2``, ``2048``, ``true``, ``"cascade-pi"``, ``[0.0, 0.5]``, ``{}`` …;
           a bare word (``cascade-pi``, ``encoder``) is taken as that string, so the shell needs no
           quotes for names

Setting a key replaces its value (a table value replaces the whole table: ``machine.deviation={}``
restores the nominal machine); missing intermediate tables are created.  The overridden data then
goes through the strict scenario reader, so a misspelt key or a bad value is a ConfigError that
names the override it came from (`OverrideError.override_key`).
"""

from __future__ import annotations

import copy
import json
import math
import re
import tomllib
from typing import Any, Mapping

from hil.errors import ConfigError

_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
_BARE_WORD = re.compile(r"[A-Za-z][A-Za-z0-9_.-]*")
_TOML_WORDS = {"true", "false", "inf", "nan"}
SET_HINT = "write KEY=VALUE with a dotted scenario key, e.g. --set machine.deviation.J=1.2"
#: the help of every command's repeatable `--set KEY=VALUE`
SET_HELP = ("override a scenario key, VALUE parsed as TOML (repeatable), e.g. --set machine.deviation.J=1.2 "
            "--set plant.sensors.encoder_counts=2048 --set run.controller=cascade-pi")


class OverrideError(ConfigError):
    """A ConfigError caused by one override; `override_key` is the dotted key it was given as."""

    def __init__(self, override_key: str, key: str, problem: str, hint: str = "") -> None:
        self.override_key = override_key
        super().__init__(key, problem, hint)


def split_key(key: str, origin: str = "--set") -> tuple[str, ...]:
    """The parts of a dotted key; ConfigError naming `origin` for an empty or non-bare part."""
    parts = tuple(key.split("."))
    if not key or not all(_BARE_KEY.fullmatch(p) for p in parts):
        raise ConfigError(f"{origin} {key!r}", "not a dotted scenario key",
                          "parts are letters, digits, _ and - joined by dots, e.g. plant.sensors.encoder_counts")
    return parts


def parse_value(text: str, origin: str = "--set") -> Any:
    """A TOML value from `text`; a bare word that is not TOML is the string itself."""
    try:
        return tomllib.loads(f"value = {text}")["value"]
    except tomllib.TOMLDecodeError as exc:
        if _BARE_WORD.fullmatch(text) and text not in _TOML_WORDS:
            return text
        raise ConfigError(origin, f"{text!r} is not a TOML value ({exc})",
                          'quote strings ("cascade-pi"), write numbers as 1.2, lists as [1, 2]') from None


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"KEY=VALUE"`` → (KEY, value) for `--set`."""
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep or not value.strip():
        raise ConfigError("--set", f"{text!r} is not KEY=VALUE", SET_HINT)
    split_key(key)
    return key, parse_value(value.strip(), f"--set {key}")


def parse_assignments(texts: list[str] | None) -> dict[str, Any]:
    """Every `--set` of a command line, in order (a repeated key: the last one wins)."""
    return dict(parse_assignment(t) for t in texts or ())


def apply_overrides(data: Mapping[str, Any], overrides: Mapping[str, Any], origin: str = "--set") -> dict[str, Any]:
    """A deep copy of `data` with each dotted key of `overrides` set to its value, in order."""
    out = copy.deepcopy(dict(data))
    for key, value in overrides.items():
        parts = split_key(key, origin)
        table = out
        for depth, part in enumerate(parts[:-1]):
            table = table.setdefault(part, {})
            if not isinstance(table, dict):
                where = ".".join(parts[: depth + 1])
                raise OverrideError(key, f"{origin} {key}", f"{where} is a value, not a table",
                                    "override the value itself or a key of a table")
        table[parts[-1]] = copy.deepcopy(value)
    return out


def owning_override(error_key: str, overrides: Mapping[str, Any]) -> str | None:
    """The override a scenario error at `error_key` comes from: the same key, a key inside it, or its table."""
    for key in overrides:
        if key == error_key or key.startswith(error_key + ".") or error_key.startswith(key + "."):
            return key
    base = error_key.split("[", 1)[0]
    return base if base != error_key and base in overrides else None


def format_value(value: Any) -> str:
    """`value` as the VALUE of a KEY=VALUE that parse_value reads back to the same value."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        if _BARE_WORD.fullmatch(value) and value not in _TOML_WORDS:
            return value
        return _toml_string(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_literal(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return "{" + ", ".join(f"{_toml_key(k)} = {_toml_literal(v)}" for k, v in value.items()) + "}"
    raise TypeError(f"no TOML form for {value!r}")


def _toml_literal(value: Any) -> str:
    """A TOML literal (strings always quoted: bare words are a command-line convenience only)."""
    return _toml_string(value) if isinstance(value, str) else format_value(value)


def _toml_string(value: str) -> str:
    """A TOML basic string: JSON's escapes are TOML's, DEL is escaped too."""
    return json.dumps(value, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.fullmatch(key) else _toml_literal(key)
