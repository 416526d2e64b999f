"""A lean in-process CAN bus: python-can's `BusABC` over deques, for two nodes of one process (the embedded bench).

python-can's `virtual` interface costs, per frame, a `deepcopy` of the message, a `queue.Queue` put and
get (a lock and a condition each) and BusABC.recv's filter loop: a third of the embedded bench tick
(bench/bus_path.py, docs/timing.md).  `LocalBus(channel, can_filters)` keeps the bus semantics the
bench relies on — every other bus on the channel gets its own copy of each frame sent, stamped with
the send's `time.time()` and `is_rx`; a bus's `can_filters` (exact standard IDs,
drivers.bus.receive_filters) decide what it is given; a frame is never delivered to its sender — and
does per frame one slot-wise copy and one `deque.append`/`popleft` (atomic in CPython).  A `recv` with a
timeout on an empty queue waits on an Event the sender sets only when someone waits, so two threads
(the lockstep plant thread) work as well as one.

Only buses of this class on the same channel name see each other (python-can `virtual` buses do not).
"""

from __future__ import annotations

import threading
import time
from collections import deque

import can

_channels: dict[str, list[LocalBus]] = {}
_channels_lock = threading.Lock()
_new_message = can.Message.__new__


def _copy(msg: can.Message, timestamp: float, channel) -> can.Message:
    """A received copy of `msg` (its own bytearray), without Message.__init__'s checks (the sender's frame passed them)."""
    c = _new_message(can.Message)
    c.timestamp = timestamp
    c.arbitration_id = msg.arbitration_id
    c.is_extended_id = msg.is_extended_id
    c.is_remote_frame = msg.is_remote_frame
    c.is_error_frame = msg.is_error_frame
    c.channel = channel
    c.dlc = msg.dlc
    c.data = bytearray(msg.data)
    c.is_fd = msg.is_fd
    c.is_rx = True
    c.bitrate_switch = msg.bitrate_switch
    c.error_state_indicator = msg.error_state_indicator
    return c


class LocalBus(can.BusABC):
    """One node's end of the in-process channel `channel` (see the module docstring)."""

    def __init__(self, channel: str | int, can_filters=None, **_ignored) -> None:
        self.channel_id = channel
        self.channel_info = f"in-process bus {channel!r}"
        ids = {f["can_id"] for f in can_filters} if can_filters else None
        self._accepts = frozenset(ids) if ids is not None else None
        self._rx: deque[can.Message] = deque()
        self._event = threading.Event()
        self._waiting = False
        super().__init__(channel=channel)
        with _channels_lock:
            self._peers = _channels.setdefault(str(channel), [])
            self._peers.append(self)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Give every other bus on the channel whose filters accept `msg.arbitration_id` its copy."""
        if self._is_shutdown:
            raise can.CanOperationError("the in-process bus is shut down")
        stamp = time.time()
        for peer in self._peers:
            if peer is self or (peer._accepts is not None and msg.arbitration_id not in peer._accepts):
                continue
            peer._rx.append(_copy(msg, stamp, self.channel_id))
            if peer._waiting:
                peer._event.set()

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The next frame for this bus; waits up to `timeout` s (None: for ever) when there is none yet."""
        rx = self._rx
        if rx:
            return rx.popleft()
        if timeout == 0:
            return None
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            self._event.clear()
            self._waiting = True
            try:
                if rx:
                    return rx.popleft()
                left = None if end is None else end - time.monotonic()
                if left is not None and left <= 0:
                    return None
                self._event.wait(left)
            finally:
                self._waiting = False
            if rx:
                return rx.popleft()

    def _recv_internal(self, timeout: float | None):
        return self.recv(timeout), True

    def shutdown(self) -> None:
        if not self._is_shutdown:
            with _channels_lock:
                if self in self._peers:
                    self._peers.remove(self)
                if not self._peers:
                    _channels.pop(str(self.channel_id), None)
        super().shutdown()
