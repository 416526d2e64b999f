"""drivers.local_bus.LocalBus: python-can bus semantics for two nodes of one process, without python-can's copies and locks."""

from __future__ import annotations

import threading
import time

import can
import pytest

from drivers.bus import open_bus, receive_filters
from drivers.local_bus import LocalBus


def _frame(fid: int, data: bytes = b"\x01\x02") -> can.Message:
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False)


def test_every_other_bus_gets_its_own_copy_and_the_sender_none(tmp_path):
    a, b, c = (LocalBus(f"ch-{tmp_path.name}") for _ in range(3))
    try:
        sent = _frame(0x21, b"\xaa\xbb")
        before = time.time()
        a.send(sent)
        got_b, got_c = b.recv(0), c.recv(0)
        assert a.recv(0) is None
        for got in (got_b, got_c):
            assert got.arbitration_id == 0x21 and bytes(got.data) == b"\xaa\xbb" and got.dlc == 2
            assert got.is_rx and got is not sent and got.timestamp >= before and not got.is_extended_id
        got_b.data[0] = 0
        assert got_c.data[0] == 0xAA and sent.data[0] == 0xAA
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_filters_decide_what_a_bus_is_given_and_order_is_kept(tmp_path):
    name = f"f-{tmp_path.name}"
    sender, picky = LocalBus(name), LocalBus(name, can_filters=receive_filters([0x22, 0x23]))
    try:
        for fid in (0x21, 0x22, 0x30, 0x23, 0x22):
            sender.send(_frame(fid))
        assert [picky.recv(0).arbitration_id for _ in range(3)] == [0x22, 0x23, 0x22] and picky.recv(0) is None
    finally:
        sender.shutdown()
        picky.shutdown()


def test_a_recv_with_a_timeout_waits_for_a_frame_from_another_thread_and_times_out_without(tmp_path):
    name = f"t-{tmp_path.name}"
    a, b = LocalBus(name), LocalBus(name)
    try:
        t0 = time.monotonic()
        assert b.recv(0.05) is None and time.monotonic() - t0 >= 0.05
        sender = threading.Timer(0.05, lambda: a.send(_frame(0x10)))
        sender.start()
        got = b.recv(10.0)
        sender.join()
        assert got is not None and got.arbitration_id == 0x10
    finally:
        a.shutdown()
        b.shutdown()


def test_open_bus_gives_the_lean_bus_for_a_virtual_spec_in_process_only(tmp_path):
    spec = f"virtual:ob-{tmp_path.name}"
    lean, other = open_bus(spec, in_process=True), open_bus(spec)
    try:
        assert isinstance(lean, LocalBus) and not isinstance(other, LocalBus)
        peer = open_bus(spec, in_process=True)
        lean.send(_frame(0x11))
        assert peer.recv(0).arbitration_id == 0x11 and other.recv(0) is None  # python-can's virtual bus is another world
        peer.shutdown()
    finally:
        lean.shutdown()
        other.shutdown()
    with pytest.raises(can.CanOperationError):
        lean.send(_frame(0x11))
