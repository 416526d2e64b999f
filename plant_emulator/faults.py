"""Injected faults of the emulated drive: the seeded frame-loss stream.

[faults] frame_loss = p is the probability that one cyclic frame is lost, in each direction. A control
period is lost when its SENSORS frame or its VOLTAGE answer is, so per period

    lost = r_1 < p  or  r_2 < p,        r_i drawn from Random(seed + FRAME_LOSS_SEED_OFFSET)

two draws per frame pair, the second one only when the first passed (P(lost) = 1 − (1 − p)²). A lost
period leaves the plant holding its previous voltage. The offline engine draws once per control tick
and the plant node once per VOLTAGE that reached it; since every period's VOLTAGE reaches a lockstep
plant, both draw the same stream and lose the same periods. `frame_lost` is the rule as a kernel over the
stream's state (plant_emulator.mt19937), for the compiled offline loop.
"""

from __future__ import annotations

import random

import numpy as np

from controllers.compiled import kernel
from plant_emulator.mt19937 import load_state, next_random, state_of

#: the frame-loss stream is Random(scenario seed + this), apart from the sensor-noise stream Random(seed)
FRAME_LOSS_SEED_OFFSET = 7919


class FrameLoss:
    """`lost()`: whether this period's frames are lost (rule above); `count` of lost periods so far."""

    __slots__ = ("p", "count", "_random")

    def __init__(self, p: float, seed: int) -> None:
        if not 0.0 <= p < 1.0:
            raise ValueError(f"frame loss probability must be in [0, 1), got {p!r}")
        self.p = p
        self.count = 0
        self._random = random.Random(seed + FRAME_LOSS_SEED_OFFSET).random

    def lost(self) -> bool:
        """Draw one period's loss (no draw at all when p = 0)."""
        p = self.p
        if p and (self._random() < p or self._random() < p):
            self.count += 1
            return True
        return False

    def kernel_state(self) -> np.ndarray:
        """The stream's state for `frame_lost` (plant_emulator.mt19937)."""
        return state_of(self._random.__self__)

    def load_kernel_state(self, state: np.ndarray, count: int) -> None:
        """Continue from a kernel's stream state and lost-period count."""
        load_state(self._random.__self__, state)
        self.count = count


@kernel
def frame_lost(mt: np.ndarray, p: float) -> bool:
    """FrameLoss.lost over the stream state `mt`: r_1 < p or r_2 < p, no draw at all when p = 0."""
    return p > 0.0 and (next_random(mt) < p or next_random(mt) < p)
