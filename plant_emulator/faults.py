"""Injected faults of the emulated drive: the seeded frame-loss stream.

[faults] frame_loss = p is the probability that one cyclic frame is lost, in each direction. A control
period is lost when its SENSORS frame or its VOLTAGE answer is, so per period

    lost = r_1 < p  or  r_2 < p,        r_i drawn from Random(seed + FRAME_LOSS_SEED_OFFSET)

two draws per frame pair, the second one only when the first passed (P(lost) = 1 − (1 − p)²). A lost
period leaves the plant holding its previous voltage. The offline engine draws once per control tick
and the plant node once per VOLTAGE that reached it; since every period's VOLTAGE reaches a lockstep
plant, both draw the same stream and lose the same periods.
"""

from __future__ import annotations

import random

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
