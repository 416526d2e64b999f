"""Control math, free of I/O and clocks: transforms, command filter, backstepping, PI, FOC."""

from controllers.factory import CONTROLLERS, build_controller, build_prefilter
from controllers.faults import ControllerFault
from controllers.foc_backstepping import BacksteppingFoc, BacksteppingFocGains
from controllers.foc_cascade_pi import CascadePiFoc, CascadePiGains
from controllers.prefilter import PrefilterPars, SpeedPrefilter
from controllers.signals import SIGNAL_NAMES

__all__ = [
    "CONTROLLERS", "build_controller", "build_prefilter", "ControllerFault", "BacksteppingFoc",
    "BacksteppingFocGains", "CascadePiFoc", "CascadePiGains", "PrefilterPars", "SpeedPrefilter", "SIGNAL_NAMES",
]
