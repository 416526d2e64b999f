"""drivers.canlog: the path check, the channel name, and LoggedBus — what it logs, what it does not, and its ends."""

from __future__ import annotations

import importlib.util
import time

import can
import pytest

from drivers import canlog
from drivers.bus import open_bus
from drivers.canlog import FrameLog, LoggedBus, channel_number, check_log_path, log_channel, log_stats, read_channel
from drivers.errors import CanLogError, DriverError
from tests.support.can_tools import CAN_LOG_FORMATS


@pytest.mark.parametrize("suffix", [".blf", ".asc", ".log", ".csv", ".trc"])
def test_every_format_of_python_can_is_accepted(tmp_path, suffix):
    assert check_log_path(tmp_path / f"bus{suffix}") == tmp_path / f"bus{suffix}"


@pytest.mark.parametrize(("name", "words"), [
    ("bus.txt", ["unknown CAN log format '.txt'", ".blf", ".mf4"]),
    ("bus", ["(no suffix)"]),
    ("nosuchdir/bus.blf", ["directory", "does not exist"]),
])
def test_a_path_it_cannot_write_is_refused_saying_why(tmp_path, name, words):
    with pytest.raises(CanLogError) as exc:
        check_log_path(tmp_path / name)
    assert isinstance(exc.value, DriverError)
    for word in words:
        assert word in str(exc.value)
    assert not (tmp_path / name).exists()


def test_a_directory_is_refused(tmp_path):
    (tmp_path / "d.blf").mkdir()
    with pytest.raises(CanLogError, match="is a directory"):
        check_log_path(tmp_path / "d.blf")


def test_mf4_without_asammdf_names_the_package_and_the_extra(tmp_path, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "asammdf" else real(name, *a))
    with pytest.raises(CanLogError) as exc:
        check_log_path(tmp_path / "bus.mf4")
    assert "asammdf" in str(exc.value) and "pmsm-bench[mf4]" in str(exc.value)


@pytest.mark.parametrize(("interface", "channel", "logged"), [
    ("socketcan", "vcan0", "vcan0"), ("socketcan", "can1", "can1"), ("pcan", "PCAN_USBBUS1", "PCAN_USBBUS1"),
    ("virtual", "pmsm-bench-4194303", "virtual0"), ("virtual", "bench", "virtual0"), ("kvaser", 0, 0),
    ("slcan", "/dev/ttyACM0@115200", "slcan0"), ("kvaser", 70000, 0),
])
def test_the_logged_channel_is_one_every_format_can_store(interface, channel, logged):
    assert log_channel(interface, channel) == logged


#: what python-can 4.6.1's can.LogReader gives as msg.channel for a frame logged on channel number n (named name)
READ_BACK = {".blf": lambda n, name: n, ".asc": lambda n, name: n, ".mf4": lambda n, name: n,
             ".trc": lambda n, name: n + 1, ".log": lambda n, name: name, ".csv": lambda n, name: None}


@pytest.mark.parametrize(("channel", "number", "log_name"), [("can1", 1, "can1"), ("virtual0", 0, "virtual0"),
                                                              (2, 2, "can2")])
@pytest.mark.parametrize("suffix", CAN_LOG_FORMATS)
def test_every_format_reads_back_the_same_channel_number(tmp_path, suffix, channel, number, log_name):
    """Frames logged on one channel read back (can.LogReader) as python-can's reader of the format gives it, and
    read_channel makes that the same number n in every format that has a channel (CSV has none)."""
    path = tmp_path / f"bus{suffix}"
    log = FrameLog(path, channel)
    for k, is_rx in enumerate([False, True, True, False]):
        log.add(can.Message(timestamp=1.0e9 + 1e-3 * k, arbitration_id=0x20 + k, data=bytes([k]), is_extended_id=False,
                            is_rx=is_rx, channel=channel))
    log.close()
    raw = [msg.channel for msg in can.LogReader(path)]
    assert raw == [READ_BACK[suffix](number, log_name)] * 4
    assert {read_channel(suffix, value) for value in raw} == ({None} if suffix == ".csv" else {number})
    assert log.stats()["channel_number"] == channel_number(channel) == number


def test_a_channel_without_a_number_is_refused():
    with pytest.raises(ValueError, match="no trailing number"):
        channel_number("virtual")


def _pair(tmp_path, name="bus.log"):
    channel = f"canlog-test-{tmp_path.name}"
    logged = open_bus(f"virtual:{channel}", log_path=tmp_path / name)
    peer = can.Bus(interface="virtual", channel=channel)
    return logged, peer


def test_sent_and_received_frames_are_logged_with_direction_time_and_channel(tmp_path):
    logged, peer = _pair(tmp_path)
    assert isinstance(logged, LoggedBus)
    logged.send(can.Message(arbitration_id=0x22, data=b"\x01\x02", is_extended_id=False))
    peer.send(can.Message(arbitration_id=0x23, data=b"\x03", is_extended_id=False))
    got = logged.recv(1.0)
    assert got.arbitration_id == 0x23 and got.is_rx and got.channel == "virtual0"
    assert logged.recv(0.0) is None
    logged.shutdown()
    peer.shutdown()
    frames = list(can.LogReader(tmp_path / "bus.log"))
    assert [(m.arbitration_id, m.is_rx, m.channel) for m in frames] == [(0x22, False, "virtual0"), (0x23, True, "virtual0")]
    assert frames[0].timestamp > 1e9 and bytes(frames[0].data) == b"\x01\x02"
    assert log_stats(logged) == {**log_stats(logged), "frames_rx": 1, "frames_tx": 1, "frames_written": 2,
                                 "frames_dropped": 0, "frames_queued": 0, "write_error": ""}


class _RefusingBus:
    """A bus whose send always fails and whose shutdown fails too."""

    channel_info = "refusing"

    def send(self, msg, timeout=None):
        raise can.CanOperationError("no buffer space")

    def recv(self, timeout=None):
        raise can.CanOperationError("interface down")

    def shutdown(self):
        raise can.CanOperationError("shutdown failed")


def test_a_refused_frame_is_not_logged_and_the_log_is_closed_even_when_the_bus_shutdown_fails(tmp_path):
    bus = LoggedBus(_RefusingBus(), FrameLog(tmp_path / "bus.blf", "can0"))
    with pytest.raises(can.CanOperationError):
        bus.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    with pytest.raises(can.CanOperationError):
        bus.recv(0.0)
    assert bus.channel_info == "refusing"  # the rest is the wrapped bus's
    with pytest.raises(can.CanOperationError, match="shutdown failed"):
        bus.shutdown()
    assert list(can.LogReader(tmp_path / "bus.blf")) == []
    assert bus.log.stats()["frames_written"] == 0


def test_a_write_error_is_reported_and_never_reaches_the_node(tmp_path):
    log = FrameLog(tmp_path / "bus.asc", "can0")

    def full_disk(_msg):
        raise OSError(28, "No space left on device")

    log._writer.on_message_received = full_disk
    for _ in range(5):
        log.add(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    log.close()
    stats = log.stats()
    assert stats["frames_written"] == 0 and stats["frames_dropped"] == 5
    assert "No space left" in stats["write_error"]


def test_close_writes_everything_queued_and_is_idempotent(tmp_path, monkeypatch):
    monkeypatch.setattr(canlog, "WRITE_PERIOD_S", 3600.0)  # the writer thread never wakes: close() writes all
    log = FrameLog(tmp_path / "bus.trc", 0)
    for k in range(1000):
        log.add(can.Message(arbitration_id=0x23, data=bytes([k % 256]), is_extended_id=False, timestamp=k * 1e-3))
    log.close()
    log.close()
    assert len(list(can.LogReader(tmp_path / "bus.trc"))) == 1000 == log.stats()["frames_rx"]


def test_a_backlog_beyond_its_cap_is_counted_not_grown(tmp_path, monkeypatch):
    monkeypatch.setattr(canlog, "MAX_BACKLOG_FRAMES", 10)
    monkeypatch.setattr(canlog, "WRITE_PERIOD_S", 0.01)
    log = FrameLog(tmp_path / "bus.log", 0)
    log.write_pending = lambda slice_s=None: 0  # a writer that stalls
    for _ in range(10):
        log.add(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    deadline = 200
    while log.add == log._queue.append and deadline:  # the writer notices the full backlog
        time.sleep(0.01)
        deadline -= 1
    log.add(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    assert log.frames_dropped == 1
    del log.write_pending
    log.close()
    assert log.stats()["frames_written"] == 10


def test_docs_list_every_format():
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "docs" / "logs.md").read_text()
    assert all(f"| `{suffix}` |" in text for suffix in canlog.LOG_FORMATS)
