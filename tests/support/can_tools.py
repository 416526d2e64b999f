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
    """candump -L on a channel, collected by a thread; `start` returns once candump provably listens."""

    def __init__(self, channel: str, bus: can.BusABC) -> None:
        self.lines: list[str] = []
        self.proc = subprocess.Popen([tool("candump"), "-L", channel], stdout=subprocess.PIPE, text=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        deadline = time.monotonic() + 60.0
        while not any("#" in line and " 7FE#" in line for line in list(self.lines)):
            assert time.monotonic() < deadline, "candump printed nothing"
            bus.send(can.Message(arbitration_id=0x7FE, data=b"\x00", is_extended_id=False))
            time.sleep(0.2)

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.strip())

    def stop(self) -> list[str]:
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(30)
        self._reader.join(10)
        return list(self.lines)
