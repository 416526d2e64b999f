"""The building blocks the FOC controllers share, by the name a report lists them under.

A controller class may say which blocks a run of it used: ``Controller.blocks(gains)`` → a tuple of the
names below (controllers/api.py); the bench writes them, with the complete gains, into every report's
``controller_info`` and every campaign row (docs/controller.md, "Building blocks").  Each block is one
function or class of controllers/, importable through controllers.api, used the same way by both
built-in controllers:

- ``speed_estimator``: speed, angle and disturbance dhat from the measured angle (speed_estimator.py);
- ``reference_feedforward``: (ω_ref' + (B/J) ω)/g_1 (speed_estimator.model_feedforward);
- ``load_feedforward``: − dhat/g_1 of the same function, dhat the speed estimator's or the speed-layer
  disturbance observer's;
- ``speed_disturbance_observer``, ``current_disturbance_observer``: observer.py on ω_m and on i_q;
- ``current_limit``: i_q* clamped to ±i_max (foc_common.limit_current);
- ``voltage_limit``: |u_dq| ≤ u_dc/√3, d axis first (transforms.limit_voltage_d_first, in output_stage);
- ``anti_windup``: the PIs back-calculate from their limited outputs (pi.py), and whatever integrates a
  limited command (the law's θhat, its filter input) is fed the limited value;
- ``decoupling``: the dq cross-coupling voltages fed forward, from κ i + (1 − κ) i*;
- ``delay_compensation``: the angle advance (D + ½) T + t_margin, in seconds (foc_common.advance_time);
- ``mtpa``, ``field_weakening``: the d-current reference of the IPMSM and the q limit √(i_max² − i_d*²)
  that goes with it (field_weakening.py); without them i_d* = 0.
"""

from __future__ import annotations

SPEED_ESTIMATOR = "speed_estimator"
REFERENCE_FEEDFORWARD = "reference_feedforward"
LOAD_FEEDFORWARD = "load_feedforward"
SPEED_DISTURBANCE_OBSERVER = "speed_disturbance_observer"
CURRENT_DISTURBANCE_OBSERVER = "current_disturbance_observer"
CURRENT_LIMIT = "current_limit"
VOLTAGE_LIMIT = "voltage_limit"
ANTI_WINDUP = "anti_windup"
DECOUPLING = "decoupling"
DELAY_COMPENSATION = "delay_compensation"
MTPA = "mtpa"
FIELD_WEAKENING = "field_weakening"

#: every block name, in the order a report lists them
BLOCK_NAMES = (SPEED_ESTIMATOR, REFERENCE_FEEDFORWARD, LOAD_FEEDFORWARD, SPEED_DISTURBANCE_OBSERVER,
               CURRENT_DISTURBANCE_OBSERVER, CURRENT_LIMIT, VOLTAGE_LIMIT, ANTI_WINDUP, DECOUPLING,
               DELAY_COMPENSATION, MTPA, FIELD_WEAKENING)


def used_blocks(switches: dict[str, bool]) -> tuple[str, ...]:
    """The names whose switch is on, in BLOCK_NAMES order; ValueError naming a name that is no block."""
    unknown = sorted(set(switches) - set(BLOCK_NAMES))
    if unknown:
        raise ValueError(f"no such building block: {', '.join(unknown)} (known: {', '.join(BLOCK_NAMES)})")
    return tuple(name for name in BLOCK_NAMES if switches.get(name, False))
