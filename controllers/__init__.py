"""Control math, free of I/O and clocks: transforms, command filter, backstepping, PI, FOC.

Imports nothing of the project; reading gains from a scenario is ``hil.config.controllers``' job.
"""

from controllers.faults import ControllerFault
from controllers.foc_backstepping import BacksteppingFoc, BacksteppingFocGains
from controllers.foc_cascade_pi import CascadePiFoc, CascadePiGains
from controllers.prefilter import PrefilterPars, SpeedPrefilter
from controllers.signals import SIGNAL_NAMES

__all__ = [
    "ControllerFault", "BacksteppingFoc", "BacksteppingFocGains", "CascadePiFoc", "CascadePiGains",
    "PrefilterPars", "SpeedPrefilter", "SIGNAL_NAMES",
]
