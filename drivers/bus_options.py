"""`--bus-opt KEY=VALUE` keys checked against the python-can interface they go to.

python-can's bus classes take ``**kwargs``; most hand them to ``BusABC.__init__``, which ignores what it does not
know, so a misspelt ``receive_own_mesages=true`` would be dropped without a word. `interface_parameters` reads an
interface's constructor: its named parameters, plus what python-can's own `can.Bus` consumes for every interface
(bit timing, ``fd``, ``state``, ``port``). The set is *exact* when the constructor's body uses ``kwargs`` only to
pass it on to ``super().__init__``; then `check_bus_options` refuses any other key (BusSpecError with the closest
name). An interface that reads keys out of ``kwargs`` itself (kvaser, pcan, neovi, …) or that cannot be imported
here (its driver missing: opening it fails with its own message) is not checked.
"""

from __future__ import annotations

import ast
import difflib
import importlib
import inspect
import textwrap
from dataclasses import dataclass
from typing import Mapping

from drivers.errors import BusSpecError

#: arguments `can.Bus` itself understands for any interface (can.util._create_bus_config and its bit timing)
GENERIC = frozenset({"bitrate", "data_bitrate", "fd", "state", "port", "timing", "f_clock", "brp", "tseg1", "tseg2",
                     "sjw", "nof_samples", "nom_brp", "nom_tseg1", "nom_tseg2", "nom_sjw", "data_brp", "data_tseg1",
                     "data_tseg2", "data_sjw", "receive_own_messages"})


@dataclass(frozen=True)
class InterfaceParameters:
    """The keyword arguments an interface takes; `exact`: no other key has any effect."""

    names: frozenset[str]
    exact: bool


def _passes_kwargs_only_to_super(function) -> bool:
    """True if `function`'s body names `kwargs` only as ``**kwargs`` of a ``super().__init__(…)`` call or to add
    to it (``kwargs.update(…)``): it reads no key out of it."""
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(function)))
    except (OSError, TypeError, SyntaxError):
        return False
    passed_on: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "__init__" \
                and isinstance(node.func.value, ast.Call) and getattr(node.func.value.func, "id", None) == "super":
            passed_on.update(id(k.value) for k in node.keywords if k.arg is None)
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.func.attr == "update":
            passed_on.add(id(node.func.value))
    uses = [n for n in ast.walk(tree) if isinstance(n, ast.Name) and n.id == "kwargs"]
    return all(id(n) in passed_on for n in uses)


def interface_parameters(interface: str) -> InterfaceParameters | None:
    """What python-can's `interface` bus class takes (None: not importable here, so not known)."""
    from can.interfaces import BACKENDS

    if interface not in BACKENDS:
        return None
    module_name, class_name = BACKENDS[interface]
    try:
        bus_class = getattr(importlib.import_module(module_name), class_name)
    except Exception:  # noqa: BLE001 - a backend without its driver raises anything from ImportError to OSError
        return None
    signature = inspect.signature(bus_class.__init__)
    named = {p.name for p in signature.parameters.values()
             if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY) and p.name != "self"}
    takes_kwargs = any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values())
    exact = not takes_kwargs or _passes_kwargs_only_to_super(bus_class.__init__)
    return InterfaceParameters(frozenset(named | GENERIC), exact)


def check_bus_options(interface: str, options: Mapping[str, object]) -> None:
    """BusSpecError naming a --bus-opt key that `interface` would ignore (only where that is known: `exact`)."""
    known = interface_parameters(interface)
    if known is None or not known.exact:
        return
    for key in options:
        if key not in known.names:
            close = difflib.get_close_matches(key, sorted(known.names), n=1, cutoff=0.6)
            hint = f"did you mean {close[0]!r}? " if close else ""
            raise BusSpecError(f"bus option {key!r}: python-can's {interface} interface takes no such argument and "
                               f"would ignore it; {hint}it takes: {', '.join(sorted(known.names))}")
