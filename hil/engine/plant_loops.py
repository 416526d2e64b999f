"""The plant node's run loops: lockstep on frames, and the fixed-period tick for real time.

They drive a plant_emulator.node.PlantNode through its primitives (sample_and_send, receive,
integrate, latch_voltage, service); the node does not know which loop drives it.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from drivers.protocol import NodeState
from hil.clock.scheduler import FixedPeriodScheduler
from plant_emulator.node import HANDSHAKE_RESEND_S, _POLL_S, PlantNode


def run_lockstep(node: PlantNode, stop: Callable[[], bool]) -> None:
    """SENSORS k, wait for VOLTAGE k, advance one period; until the duration is done or `stop()`.

    Before a controller has answered (INIT, DISABLED) the plant repeats SENSORS k every
    HANDSHAKE_RESEND_S without advancing. RUNNING and no VOLTAGE k within `lockstep_timeout_s`:
    watchdog trip, then (as in FAULT) the period advances with 0 V after each timeout.
    """
    node.set_answer_window(0)
    clock = node.clock
    ts = node.cfg.ts_s
    timeout = node.cfg.lockstep_timeout_s
    while not node.finished and not stop():
        node.sample_and_send()
        start = clock()
        resend_at = start + HANDSHAKE_RESEND_S
        deadline = start + timeout
        while True:
            now = clock()
            node.service(now)
            waiting = node.state in (NodeState.INIT, NodeState.DISABLED)
            wake = min(deadline, resend_at) if waiting else deadline
            if node.receive(max(0.0, min(_POLL_S, wake - now))):
                break
            if stop():
                return
            now = clock()
            if waiting:
                if now >= resend_at:
                    node.resend_sensors()
                    resend_at = now + HANDSHAKE_RESEND_S
                    deadline = now + timeout
            elif now >= deadline:
                node.watchdog_expired()
                break
        node.integrate(ts)
        node.latch_voltage()
        node.k += 1


def run_node(node: PlantNode, mode: str, stop: threading.Event, realtime_priority: bool = False) -> None:
    """Run `node` in `mode` ("lockstep" | "realtime") until its duration is done or `stop` is set,
    then `node.stop()` (zero voltage, last status). Real time asks for SCHED_FIFO etc. only with
    `realtime_priority` (hil.clock.scheduler's realtime=True)."""
    try:
        if mode == "lockstep":
            run_lockstep(node, stop.is_set)
        else:
            scheduler = FixedPeriodScheduler(node.cfg.plant_period_s, realtime=realtime_priority)
            scheduler.run(RealtimeTick(node, stop.is_set), stop=stop)
    finally:
        node.stop()


class RealtimeTick:
    """The scheduler's tick for real-time mode: ``tick(j, t_due_s)`` runs plant tick j.

    Skipped deadlines (j jumped) are integrated first with the voltage held and counted in
    `node.overruns`; SENSORS go out when j is a multiple of the plant period divider. The watchdog
    counts executed ticks that brought no valid VOLTAGE (a stall of this process is no trip).
    """

    def __init__(self, node: PlantNode, stop: Callable[[], bool]) -> None:
        self.node = node
        self.stop = stop
        self.divider = node.cfg.plant_period_divider
        self.dt = node.cfg.plant_period_s
        self.watchdog_ticks = node.cfg.watchdog_periods * self.divider
        self._j_next = 0
        self._idle_ticks = 0
        node.set_answer_window(node.cfg.watchdog_periods - 1)

    def __call__(self, j: int, t_due_s: float) -> bool:
        node = self.node
        if self.stop() or node.finished:
            return False
        dt = self.dt
        while self._j_next < j and not node.finished:
            node.integrate(dt)
            node.overruns += 1
            self._advance_j()
        if node.finished:
            return False
        accepted = node.voltages_accepted
        while node.receive(0.0):
            pass
        if node.voltages_accepted != accepted or node.state is not NodeState.RUNNING:
            self._idle_ticks = 0
        else:
            self._idle_ticks += 1
            if self._idle_ticks >= self.watchdog_ticks:
                node.watchdog_expired()
        node.latch_voltage()
        if j % self.divider == 0:
            node.sample_and_send()
        node.service(t_due_s)
        node.integrate(dt)
        self._advance_j()
        return True

    def _advance_j(self) -> None:
        self._j_next += 1
        if self._j_next % self.divider == 0:
            self.node.k = self._j_next // self.divider
