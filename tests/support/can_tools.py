"""can-utils from the tests: find a tool, and candump -L collected by a thread; the CAN-log formats under test."""

from __future__ import annotations

import importlib.util
import shutil
import signal
import subprocess
import threading
import time

import can
import pytest

#: every --can-log format; .mf4 is marked mf4 (tests/run-all runs it with the overlay venv that has asammdf)
#: and skipped, with the extra to install, where asammdf is missing
CAN_LOG_FORMATS = [".blf", ".asc", ".log", ".csv", ".trc",
                   pytest.param(".mf4", marks=[pytest.mark.mf4, pytest.mark.skipif(
                       importlib.util.find_spec("asammdf") is None, reason="asammdf is not installed (pmsm-bench[mf4])")])]


def tool(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} not found: install can-utils (apt-get install can-utils)")
    return path


class Candump:
    """candump -L on a channel, collected by a thread; `start` returns once candump provably listens, `stop` once
    it has provably logged every frame sent before the call (a marker frame, MARKER_ID, at either end)."""

    #: the marker frames' ID (logs under test skip it) and data: b"\x00" at the start, b"\x01" at the end
    MARKER_ID = 0x7FE

    def __init__(self, channel: str, bus: can.BusABC) -> None:
        self.channel = channel
        self.lines: list[str] = []
        self.proc = subprocess.Popen([tool("candump"), "-L", channel], stdout=subprocess.PIPE, text=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        deadline = time.monotonic() + 60.0
        while not self._seen(b"\x00"):
            assert time.monotonic() < deadline, "candump printed nothing"
            bus.send(can.Message(arbitration_id=self.MARKER_ID, data=b"\x00", is_extended_id=False))
            time.sleep(0.2)

    def _seen(self, data: bytes) -> bool:
        tail = f" {self.MARKER_ID:03X}#{data.hex().upper()}"
        return any(line.endswith(tail) for line in list(self.lines))

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.strip())

    def stop(self, drain_timeout_s: float = 60.0) -> list[str]:
        """The log, once the end marker sent now has come through (candump reads the socket in order, so every
        earlier frame has too) — or after `drain_timeout_s` without it (a downed link: the log is what it is)."""
        try:
            with can.Bus(interface="socketcan", channel=self.channel) as bus:
                bus.send(can.Message(arbitration_id=self.MARKER_ID, data=b"\x01", is_extended_id=False))
        except can.CanError:
            pass  # the interface is down: nothing more can arrive either
        else:
            deadline = time.monotonic() + drain_timeout_s
            while not self._seen(b"\x01") and self.proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.05)
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(30)
        self._reader.join(10)
        return list(self.lines)
