"""An example pmsm-bench controller plug-in: `ActiveDampingPi` (entry point ``active-damping-pi``)."""

from pmsm_example_law.law import ActiveDampingPi, ActiveDampingPiGains

__all__ = ["ActiveDampingPi", "ActiveDampingPiGains"]
