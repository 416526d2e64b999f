"""The controller node's state machine and fault reasons.

    IDLE ──enable──▶ RUNNING ──disable──▶ IDLE
      ▲                 │ fault (stale SENSORS, non-finite value, plant fault bits, plant silent)
      └────clear─────── FAULT   (latched: zero voltage until an explicit clear)
"""

from __future__ import annotations

import enum


class CtrlState(enum.IntEnum):
    IDLE = 0
    RUNNING = 1
    FAULT = 2


class CtrlFault(enum.IntFlag):
    """Fault bits reported in CTRL_STATUS (bit i = value 2**i)."""

    NONE = 0
    SENSORS_STALE = 1        # no fresh SENSORS for `stale_ticks` ticks
    NONFINITE = 2            # a non-finite or out-of-range value inside the controller
    PLANT_FAULT = 4          # the plant reported fault bits
    PLANT_SILENT = 8         # no SENSORS at all within the lockstep timeout (plant gone)
    ENCODE = 16              # a voltage could not be encoded (would have been out of range)


FAULT_TEXT = {
    CtrlFault.SENSORS_STALE: "no fresh SENSORS frame for {n} ticks",
    CtrlFault.NONFINITE: "non-finite or out-of-range value in the controller",
    CtrlFault.PLANT_FAULT: "plant reported a fault",
    CtrlFault.PLANT_SILENT: "plant silent (no SENSORS within the lockstep timeout)",
    CtrlFault.ENCODE: "voltage out of the wire range",
}


def describe(faults: CtrlFault, stale_ticks: int = 3) -> list[str]:
    """Readable lines for the set fault bits."""
    return [text.format(n=stale_ticks) for bit, text in FAULT_TEXT.items() if faults & bit]
