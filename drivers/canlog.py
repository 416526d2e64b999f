"""A CAN log of one node: every frame it sends and receives, in one of python-can's file formats.

`LoggedBus(bus, FrameLog(path, channel))` stands in for the opened bus (``drivers.bus.open_bus(...,
log_path=PATH)`` builds it): its `send` and `recv` are the bus's, and each frame that was sent
(``is_rx=False``, once it left) or received (``is_rx=True``, once the node took it) is handed to the
log, with the log's channel name set, stamped with the wall-clock time it was handed over — never
earlier than the frame before it.  So every format holds the frames in the order the node
saw them with time running forwards; a received frame's driver timestamp (the kernel's arrival time
on SocketCAN, the sender's time on python-can's virtual bus) is not kept, since a frame received
after one was sent but stamped before it would run the log's time backwards (before: 23–152 such
steps in a 2-s run, up to 13 ms, and an .asc writer that printed such frames with absolute epoch
times).  Frames a send refused
are not on the bus and are not logged.  Anything else (``state``, ``channel_info``, filters) is the
wrapped bus's.

The format follows the file suffix, as python-can's ``can.Logger`` picks it (LOG_FORMATS).  The
per-frame cost in the node is one ``deque.append`` (bench/canlog_cost.py); a writer thread formats
and writes the frames every WRITE_PERIOD_S, in slices of at most WRITE_SLICE_S of work with a short
sleep between, so a control loop waking meanwhile waits for the interpreter lock for one slice at
most.  `FrameLog.close()` writes what is queued and closes the file (BLF and MF4 write their
headers there); it is idempotent and also runs at interpreter exit.  `LoggedBus.shutdown()`
shuts the bus down and closes the log.

If the file cannot be written (disk full, …) the log stops writing, says why in `stats()`
(``write_error``) and counts what it could not write; the node's loop never sees the failure.
"""

from __future__ import annotations

import atexit
import importlib.util
import re
import time
from collections import deque
from pathlib import Path
from typing import Any

import can

from drivers.errors import CanLogError
from drivers.periodic import PeriodicThread

#: file suffix → what it is (the formats can.Logger writes and can.LogReader reads back)
LOG_FORMATS = {
    ".blf": "Vector binary logging format (CANalyzer, CANoe, python-can)",
    ".asc": "Vector ASCII trace",
    ".log": "candump -l / -L format of can-utils (canplayer, cantools decode)",
    ".csv": "python-can CSV: timestamp, ID, flags, DLC, data (no direction or channel column)",
    ".trc": "PEAK-System trace (PCAN-View)",
    ".mf4": "ASAM MDF 4 bus logging (needs the Python package asammdf)",
}
#: formats that cannot hold the CAN FD profile's frames (python-can 4.6): suffix → what happens to an FD frame.
#: .blf, .asc, .log and .mf4 keep the bytes and the FD and BRS flags; .csv the bytes only (replay reads it: the IDs
#: say which frames are FD)
FD_UNSUPPORTED = {".trc": "python-can's TRC writer drops every CAN FD frame ('Logging CAN FD is not implemented')"}
#: formats that need a package python-can does not install: suffix → (import name, how to install)
NEEDS_PACKAGE = {".mf4": ("asammdf", "pip install 'pmsm-bench[mf4]'")}
#: the writer thread wakes this often [s]
WRITE_PERIOD_S = 0.05
#: longest stretch of writing before the writer sleeps WRITE_PAUSE_S and lets a waiting loop run [s]
WRITE_SLICE_S = 50e-6
WRITE_PAUSE_S = 100e-6
#: frames queued for the writer at most (10 minutes of the bench's 4.3 frames per 1-ms period);
#: beyond it a frame is counted in `frames_dropped` instead of growing memory without bound
MAX_BACKLOG_FRAMES = 2_600_000
#: python-can's text and binary formats store a channel number ≤ this (BLF: 16 bit, 1-based)
_CHANNEL_NUMBER_MAX = 255
_NUMBERED_CHANNEL = re.compile(r"[A-Za-z_][A-Za-z_]*?(\d+)")
#: suffix → what python-can's reader adds to the channel number n its writer was given (python-can 4.6.1):
#: the TRC writer stores PEAK's 1-based bus n + 1 and the reader returns it as stored; BLF and ASC store n + 1
#: (Vector's CAN 1 for n = 0) and their readers subtract the 1 again; MF4 stores n; candump's .log the name
READ_CHANNEL_OFFSET = {".trc": 1}


def check_log_path(path: str | Path, fd: bool = False) -> Path:
    """`path` as a CAN log file the bench can write: a known suffix, its package installed, an existing
    directory; `fd`: a format that holds CAN FD frames (FD_UNSUPPORTED).  Raises CanLogError saying what is
    wrong and what to do; nothing is created."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in LOG_FORMATS:
        known = ", ".join(LOG_FORMATS)
        raise CanLogError(f"{path}: unknown CAN log format {path.suffix or '(no suffix)'!r}; the suffix picks it: {known}")
    if fd and suffix in FD_UNSUPPORTED:
        raise CanLogError(f"{path}: the CAN FD profile (--fd) cannot be logged as {suffix}: {FD_UNSUPPORTED[suffix]}; "
                          "log to .blf, .asc or .log")
    if suffix in NEEDS_PACKAGE:
        package, how = NEEDS_PACKAGE[suffix]
        if importlib.util.find_spec(package) is None:
            raise CanLogError(f"{path}: the {suffix} format needs the Python package {package}, which is not "
                              f"installed: {how} (or log to .blf and convert later with "
                              "`python -m can.logconvert`)")
    if path.is_dir():
        raise CanLogError(f"{path} is a directory; give a file name such as {path / 'bus.blf'}")
    if not path.parent.is_dir():
        raise CanLogError(f"{path}: directory {path.parent} does not exist")
    return path


def log_channel(interface: str, channel: str | int) -> str | int:
    """The channel name frames are logged under: the bus's own when it is a numbered interface name
    (``vcan0``, ``can1``, ``PCAN_USBBUS1``) or a small number, else ``<interface>0`` (``virtual0``),
    so every format can store it (BLF, ASC, TRC and MF4 keep only its number, `channel_number`)."""
    if isinstance(channel, int):
        return channel if 0 <= channel <= _CHANNEL_NUMBER_MAX else 0
    match = _NUMBERED_CHANNEL.fullmatch(channel)
    if match and int(match.group(1)) <= _CHANNEL_NUMBER_MAX:
        return channel
    return f"{interface}0"


def channel_number(channel: str | int) -> int:
    """The number n of a logged channel (`log_channel`): the name's trailing number (``vcan0`` → 0, ``can1`` → 1,
    ``PCAN_USBBUS1`` → 1, as python-can's ``can.util.channel2int``) or the number itself.  Vector's tools show
    it as CAN n + 1, PCAN-View as bus n + 1."""
    number = can.util.channel2int(channel)
    if number is None:
        raise ValueError(f"{channel!r} is not a channel name log_channel gives (no trailing number)")
    return number


def read_channel(suffix: str, channel: str | int | None) -> int | None:
    """The channel number n (`channel_number`) of a frame python-can's ``can.LogReader`` read from a `suffix` log
    with the channel it read (``msg.channel``): BLF, ASC and MF4 give n, TRC n + 1 (READ_CHANNEL_OFFSET), candump
    ``.log`` the name (``vcan0``); None where the format has no channel (CSV)."""
    if channel is None:
        return None
    number = can.util.channel2int(channel)
    return None if number is None else number - READ_CHANNEL_OFFSET.get(suffix.lower(), 0)


class FrameLog:
    """Frames queued by the node (`add`), written to `path` by a writer thread; `close()` ends it."""

    def __init__(self, path: str | Path, channel: str | int) -> None:
        self.path = check_log_path(path)
        self.channel = channel
        self.format = self.path.suffix.lower()
        try:
            self._writer = can.Logger(self.path)
        except Exception as exc:  # OSError, or a writer that cannot start (its package's own error)
            raise CanLogError(f"cannot write the CAN log {self.path}: {type(exc).__name__}: {exc}") from exc
        self._queue: deque[can.Message] = deque()
        #: the per-frame call: `add(msg)` queues one frame (the deque's own append while there is room)
        self.add = self._queue.append
        self.frames_rx = 0
        self.frames_tx = 0
        self.frames_dropped = 0
        self.write_cpu_s = 0.0
        self.write_error = ""
        self._closed = False
        self._writer_thread = PeriodicThread(f"canlog-{self.path.name}", WRITE_PERIOD_S, self._write_period)
        atexit.register(self.close)

    # ---- writer side -----------------------------------------------------------------------
    def _write_period(self) -> None:
        """One wake of the writer thread: refuse frames while the backlog is full, write in slices."""
        if len(self._queue) >= MAX_BACKLOG_FRAMES:
            self.add = self._count_dropped
        self.write_pending(WRITE_SLICE_S)
        if len(self._queue) < MAX_BACKLOG_FRAMES:
            self.add = self._queue.append

    def _count_dropped(self, _msg: can.Message) -> None:
        self.frames_dropped += 1

    def write_pending(self, slice_s: float | None = None) -> int:
        """Write the frames queued so far; with `slice_s`, pause WRITE_PAUSE_S after each `slice_s` of
        work.  Returns the number of frames written (after a write error: counted as dropped)."""
        cpu0 = time.thread_time()
        queue, on_message = self._queue, self._writer.on_message_received
        clock = time.perf_counter
        written = 0
        slice_end = clock() + slice_s if slice_s is not None else float("inf")
        for _ in range(len(queue)):
            msg = queue.popleft()
            if self.write_error:
                self.frames_dropped += 1
                continue
            try:
                on_message(msg)
            except Exception as exc:  # noqa: BLE001 - a full disk must not reach the control loop
                self.write_error = f"{type(exc).__name__}: {exc}"
                self.frames_dropped += 1
                continue
            if msg.is_rx:
                self.frames_rx += 1
            else:
                self.frames_tx += 1
            written += 1
            if clock() >= slice_end:
                time.sleep(WRITE_PAUSE_S)
                slice_end = clock() + slice_s
        self.write_cpu_s += time.thread_time() - cpu0
        return written

    # ---- end -------------------------------------------------------------------------------
    def stats(self) -> dict[str, Any]:
        """What the log holds (exact after close()): path, format, frames received / sent / written,
        frames it could not keep (goal 0) and the write error, if any."""
        return {"path": str(self.path), "format": self.format.lstrip("."), "channel": self.channel,
                "channel_number": channel_number(self.channel),
                "frames_rx": self.frames_rx, "frames_tx": self.frames_tx,
                "frames_written": self.frames_rx + self.frames_tx, "frames_dropped": self.frames_dropped,
                "frames_queued": len(self._queue), "write_cpu_s": self.write_cpu_s, "write_error": self.write_error}

    def close(self) -> None:
        """Write every queued frame and close the file. Safe to call more than once, from any thread."""
        if self._closed:
            return
        self._closed = True
        self._writer_thread.stop()
        self.write_pending()
        try:
            self._writer.stop()
        except Exception as exc:  # noqa: BLE001 - the file could not be finished; say so in stats()
            self.write_error = self.write_error or f"{type(exc).__name__}: {exc}"
        atexit.unregister(self.close)


class LoggedBus:
    """`bus` whose sent and received frames also go to `log` (python-can's BusABC surface otherwise)."""

    def __init__(self, bus: can.BusABC, log: FrameLog) -> None:
        self.bus = bus
        self.log = log
        self._channel = log.channel
        self._bus_send = bus.send
        self._bus_recv = bus.recv
        self._clock = time.time
        #: the last stamp given: t_k = max(time.time(), t_(k-1)) — time.time() may step back when the system
        #: clock is adjusted (the node's loop is the one thread that sends and receives on its bus)
        self._last_s = 0.0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send `msg` on the bus; once sent, log it (is_rx=False, the log's channel, stamped now)."""
        self._bus_send(msg, timeout)
        now_s = self._clock()
        if now_s < self._last_s:
            now_s = self._last_s
        msg.timestamp = self._last_s = now_s
        msg.is_rx = False
        msg.channel = self._channel
        self.log.add(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """The bus's next frame (None after `timeout`), logged with is_rx=True, the log's channel, stamped now."""
        msg = self._bus_recv(timeout)
        if msg is not None:
            now_s = self._clock()
            if now_s < self._last_s:
                now_s = self._last_s
            msg.timestamp = self._last_s = now_s
            msg.is_rx = True
            msg.channel = self._channel
            self.log.add(msg)
        return msg

    def shutdown(self) -> None:
        """Shut the bus down, then write what is queued and close the log (also when the bus fails to)."""
        try:
            self.bus.shutdown()
        finally:
            self.log.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self.bus, name)

    def __enter__(self) -> LoggedBus:
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()


def log_stats(bus: can.BusABC) -> dict[str, Any] | None:
    """`FrameLog.stats()` of a LoggedBus (exact once it is shut down), None for a bus without a log."""
    return bus.log.stats() if isinstance(bus, LoggedBus) else None
