"""Controller classes named by module path (``tests.support.plugin_laws:Class``) in the plug-in tests:
one good, the rest each breaking one rule of the controller API (controllers/api.py)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from controllers.api import API_VERSION, FocSignals
from controllers.foc_cascade_pi import CascadePiFoc


class RenamedCascade(CascadePiFoc):
    """The cascaded PI as a plug-in of its own: section [controller.renamed_cascade], version 2.3."""

    NAME = "renamed_cascade"
    VERSION = "2.3"


@dataclass(frozen=True)
class HoldGains:
    volts: float = 0.0


class NanAfter(CascadePiFoc):
    """The cascaded PI that answers NaN from its 100th step on (a plug-in bug the bench must catch)."""

    VERSION = "0.0.1"

    def reset(self) -> None:
        super().reset()
        self.steps = 0

    def step(self, *args):
        self.steps += 1
        u = super().step(*args)
        return (math.nan, u[1]) if self.steps >= 100 else u


class FutureApi:
    API_VERSION = API_VERSION + 1
    gains_cls = HoldGains

    def __init__(self, nominal, gains) -> None:
        self.signals = FocSignals()

    def reset(self) -> None:
        pass

    def step(self, *args):
        return 0.0, 0.0


@dataclass(frozen=True)
class GainsWithoutDefault:
    k: float


class NeedsAGain(FutureApi):
    API_VERSION = API_VERSION
    gains_cls = GainsWithoutDefault


class NoSignals(FutureApi):
    API_VERSION = API_VERSION

    def __init__(self, nominal, gains) -> None:
        self.signals = {}
