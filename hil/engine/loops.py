"""The bench's two bus clocks, one loop body each, serving either node (plant or controller).

ros2_control's read → update → write is the model; on this bus a period is

    start(t_s)      the period opens: the plant holds the newest voltage and sends SENSORS k (its output
                    must carry the state at the period's start); the controller takes t_s as its deadline
    read(timeout_s) frames in; True once the period's input is in (VOLTAGE at the plant, SENSORS at the
                    controller)
    update()        the period's work: the plant integrates one period; the controller answers with
                    VOLTAGE k at once (its output must leave the moment it is computed); slow frames

and the clock decides the order and the waiting, through the `Node` protocol below:

- lockstep (`run_lockstep`, on frames): start → read, blocking in slices of `poll_s` until the input
  is in or `silence` says to go on without it → update. The plant's answer is its peer's input, so
  only the traffic paces the run. A node whose peer is gone ends the run through `done`.
- fixed period (`FixedPeriodTick` on hil.clock.scheduler.FixedPeriodScheduler): deadlines the scheduler
  skipped are `skip`ped first, then read(0) (drain: the newest input) → start → update, so the newest
  input acts within the tick.
- cooperative (`embedded_plant_ticks`): the plant of an embedded real-time run ticks inside the
  controller's scheduler tick, through the same FixedPeriodTick, just before the controller's own.

`run_node` runs the plant process's node under either clock; `await_first_sensors` and
`collect_status` are the controller's phases before and after its loop in a bench run.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Protocol

from drivers.protocol import Msg
from hil.clock.loopstats import LoopStats, LoopSummary
from hil.clock.scheduler import FixedPeriodScheduler


class Node(Protocol):
    """What the loops drive (plant_emulator.node.PlantNode, hil.engine.controller_node.ControllerNode)."""

    def begin_lockstep(self) -> None:
        """Settings of the lockstep clock (answer window, watchdog kind, no deadlines)."""

    def begin_fixed_period(self, stats: LoopStats | None = None) -> None:
        """Settings of the fixed-period clock; `stats` of the scheduler when there is one."""

    def done(self) -> bool:
        """The run is over (duration done, stop asked, peer gone, …)."""

    def start(self, t_s: float) -> None:
        """Open a period at `t_s` (perf_counter clock: the tick's deadline, or now in lockstep)."""

    def read(self, timeout_s: float) -> bool:
        """Take the frames of up to `timeout_s` (0: those queued); True once the period's input is in."""

    def update(self) -> None:
        """The period's work."""

    def skip(self) -> None:
        """A fixed-period deadline the scheduler skipped."""

    def poll_s(self, now_s: float) -> float:
        """Lockstep: housekeeping due at `now_s`, and how long the next read may block."""

    def silence(self, now_s: float) -> bool:
        """Lockstep, the input not in yet: act on the wait so far; True to run the period without it."""


def _never() -> bool:
    return False


def run_lockstep(node: Node, stop: Callable[[], bool] = _never) -> None:
    """Periods paced by frames until `node.done()` or `stop()`: start → read (wait) → update."""
    clock = time.perf_counter
    node.begin_lockstep()
    while not (node.done() or stop()):
        node.start(clock())
        while not node.read(node.poll_s(clock())):
            if stop():
                return
            go_on = node.silence(clock())
            if node.done():
                return
            if go_on:
                break
        node.update()


class FixedPeriodTick:
    """The fixed-period loop body for one node: `tick(k, t_due_s)` runs period k, False when the run is over.

    A jump in k (deadlines the scheduler skipped) is caught up first with `skip`; then
    read(0) → start(t_due_s) → update. Once the node is done (or `stop()`), every later call returns
    False at once, so a caller that ignores the answer (an embedded plant) runs nothing more.
    """

    def __init__(self, node: Node, stop: Callable[[], bool] = _never, stats: LoopStats | None = None) -> None:
        self.node = node
        self.stop = stop
        self._k_next = 0
        self._over = False
        # bound once: the tick runs every period
        self._read, self._start, self._update, self._done = node.read, node.start, node.update, node.done
        node.begin_fixed_period(stats)

    def __call__(self, k: int, t_due_s: float) -> bool:
        if self._over or self.stop():
            return False
        if self._k_next < k:
            self._catch_up(k)
            if self._over:
                return False
        self._k_next = k + 1
        self._read(0.0)
        self._start(t_due_s)
        self._update()
        self._over = over = self._done()
        return not over

    def _catch_up(self, k: int) -> None:
        """The deadlines before k that the scheduler skipped, one `skip` each, until the node is done."""
        node = self.node
        while self._k_next < k:
            node.skip()
            self._k_next += 1
            if node.done():
                self._over = True
                return


def run_fixed_period(node: Node, scheduler: FixedPeriodScheduler, stop: threading.Event,
                     before_tick: Callable[[int], None] | None = None, n_ticks: int | None = None) -> LoopSummary:
    """Tick `node` on `scheduler` until it is done, `stop` is set or `n_ticks` passed; the loop's summary.

    `before_tick(k)` runs first in every tick (the embedded plant's periods, `embedded_plant_ticks`).
    """
    tick = FixedPeriodTick(node, stop.is_set, scheduler.stats)
    if before_tick is None:
        return scheduler.run(tick, n_ticks=n_ticks, stop=stop)

    def tick_after(k: int, t_due_s: float) -> bool:
        before_tick(k)
        return tick(k, t_due_s)

    return scheduler.run(tick_after, n_ticks=n_ticks, stop=stop)


def embedded_plant_ticks(plant: Node, stop: Callable[[], bool], periods_per_tick: int) -> Callable[[int], None]:
    """`before_tick` for run_fixed_period: `periods_per_tick` plant periods of `plant` per control tick,
    numbered by the control ticks executed, so a skipped deadline pauses simulated time (a stall of this
    process stalls both sides alike) instead of holding a voltage over it."""
    tick = FixedPeriodTick(plant, stop)
    executed = 0
    clock = time.perf_counter

    def before_tick(_k: int) -> None:
        nonlocal executed
        if executed < 0:
            return
        j = executed * periods_per_tick
        for i in range(periods_per_tick):
            if not tick(j + i, clock()) and not stop():
                plant.stop()  # its duration is done: STOPPED ends a run whose controller faulted
                executed = -1
                return
        executed += 1

    return before_tick


def run_node(node, mode: str, stop: threading.Event, realtime_priority: bool = False) -> None:
    """Run a plant_emulator.node.PlantNode in `mode` ("lockstep" | "realtime") until its duration is done
    or `stop` is set, then `node.stop()` (zero voltage, last status). Real time ticks every plant period
    and asks for SCHED_FIFO etc. only with `realtime_priority` (hil.clock.scheduler's realtime=True)."""
    try:
        if mode == "lockstep":
            run_lockstep(node, stop.is_set)
        else:
            scheduler = FixedPeriodScheduler(node.cfg.plant_period_s, realtime=realtime_priority)
            run_fixed_period(node, scheduler, stop)
    finally:
        node.stop()


def await_first_sensors(node, timeout_s: float) -> bool:
    """Read frames until a hil.engine.controller_node.ControllerNode has the plant's first SENSORS frame
    (True; also when stopped meanwhile); False when `timeout_s` passes or the plant is gone first.
    The frame stays fresh: the loop that follows answers it."""
    deadline = time.monotonic() + timeout_s
    while not node.read(0.05):
        if node.stop_event.is_set():
            return True
        if time.monotonic() > deadline or not node.plant_alive():
            return False
    return True


def collect_status(node, seconds: float) -> None:
    """After a run: keep reading the plant's PLANT_STATUS for `seconds`, so its final counters reach the
    controller node's report (nothing else is acted on any more)."""
    endpoint = node.endpoint
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        frame = endpoint.recv(0.01)
        if frame is None or frame.is_error_frame:
            continue
        got = endpoint.receiver.receive(frame.arbitration_id, frame.data)
        if got is not None and got[0] is Msg.PLANT_STATUS:
            node.take_plant_status(got[1])
