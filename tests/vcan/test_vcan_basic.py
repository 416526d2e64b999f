"""The kernel CAN stack itself, through python-can's socketcan interface and can-utils.

Classic and FD frames between two sockets, kernel receive filters, cansend/candump interop,
kernel receive timestamps, and vcan creation by ``drivers.vcan``.
"""

from __future__ import annotations

import os
import re
import select
import shutil
import socket
import struct
import subprocess
import time

import can
import pytest

from drivers.vcan import CANFD_MTU, VcanUnavailable, ensure_vcan, probe

#: vcan tests are marked one way: through the vcan_channel fixture (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("vcan_channel")

RECV_TIMEOUT_S = 5.0  # generous: Python in the micro-VM is ~20x slower
FD_LENGTHS = (0, 1, 8, 12, 16, 20, 24, 32, 48, 64)


def open_bus(channel: str, **kwargs) -> can.BusABC:
    return can.Bus(interface="socketcan", channel=channel, fd=True, **kwargs)


def recv_all(bus: can.BusABC, count: int) -> list[can.Message]:
    frames = []
    for _ in range(count):
        frame = bus.recv(RECV_TIMEOUT_S)
        assert frame is not None, f"only {len(frames)} of {count} frames arrived"
        frames.append(frame)
    return frames


@pytest.fixture
def fd_channel(vcan_channel: str) -> str:
    if not probe(vcan_channel).fd_capable:
        pytest.skip(f"{vcan_channel} has MTU {probe(vcan_channel).mtu}: CAN FD needs "
                    f"`sudo ip link set {vcan_channel} down && sudo ip link set {vcan_channel} mtu {CANFD_MTU} "
                    f"&& sudo ip link set up {vcan_channel}`")
    return vcan_channel


def test_two_buses_exchange_classic_frames_both_ways(vcan_channel):
    with open_bus(vcan_channel) as a, open_bus(vcan_channel) as b:
        a.send(can.Message(arbitration_id=0x123, data=b"\x01\x02\x03", is_extended_id=False))
        b.send(can.Message(arbitration_id=0x1ABCDEF0, data=bytes(range(8)), is_extended_id=True))
        (at_b,), (at_a,) = recv_all(b, 1), recv_all(a, 1)
        assert a.recv(0.1) is None  # own frames are not echoed to the sending socket
    assert (at_b.arbitration_id, at_b.is_extended_id, bytes(at_b.data), at_b.dlc) == (0x123, False, b"\x01\x02\x03", 3)
    assert (at_a.arbitration_id, at_a.is_extended_id, bytes(at_a.data)) == (0x1ABCDEF0, True, bytes(range(8)))
    assert not at_b.is_fd and not at_a.is_fd and at_b.channel == vcan_channel


def test_fd_frames_of_every_length_keep_payload_and_flags(fd_channel):
    sent = [can.Message(arbitration_id=0x200 + n, data=bytes((n + k) % 256 for k in range(n)), is_fd=True,
                        bitrate_switch=bool(n % 2), is_extended_id=False) for n in FD_LENGTHS]
    with open_bus(fd_channel) as a, open_bus(fd_channel) as b:
        for frame in sent:
            a.send(frame)
        received = recv_all(b, len(sent))
    for tx, rx in zip(sent, received):
        assert rx.is_fd and rx.arbitration_id == tx.arbitration_id
        assert bytes(rx.data) == bytes(tx.data) and rx.bitrate_switch == tx.bitrate_switch


def test_second_channel_is_a_separate_bus(vcan_channel, vcan_channel_2):
    assert vcan_channel_2 != vcan_channel
    with open_bus(vcan_channel) as a, open_bus(vcan_channel_2) as other, open_bus(vcan_channel) as b:
        a.send(can.Message(arbitration_id=0x42, data=b"\xaa", is_extended_id=False))
        assert recv_all(b, 1)[0].arbitration_id == 0x42
        assert other.recv(0.2) is None


def _raw_ids(sock: socket.socket, wait_s: float) -> list[tuple[int, bool]]:
    """(id, extended) of every frame waiting on the socket, read below python-can (no software filter)."""
    ids = []
    while select.select([sock], [], [], wait_s)[0]:
        can_id, = struct.unpack_from("=I", sock.recv(CANFD_MTU))
        extended = bool(can_id & socket.CAN_EFF_FLAG)
        ids.append((can_id & (socket.CAN_EFF_MASK if extended else socket.CAN_SFF_MASK), extended))
    return ids


def test_kernel_receive_filters_admit_only_configured_ids(vcan_channel):
    filters = [{"can_id": 0x100, "can_mask": 0x7F0, "extended": False},
               {"can_id": 0x18FF0001, "can_mask": 0x1FFFFFFF, "extended": True}]
    offered = [(0x100, False), (0x10F, False), (0x110, False), (0x100, True), (0x18FF0001, True),
               (0x18FF0002, True), (0x7FF, False)]
    with open_bus(vcan_channel, can_filters=filters) as filtered, open_bus(vcan_channel) as sender:
        for can_id, extended in offered:
            sender.send(can.Message(arbitration_id=can_id, data=b"\x00", is_extended_id=extended))
        admitted = _raw_ids(filtered.socket, 0.5)
    assert admitted == [(0x100, False), (0x10F, False), (0x18FF0001, True)]


def _require(tool: str) -> str:
    path = shutil.which(tool)
    if path is None:
        pytest.skip(f"{tool} not found: install can-utils (`sudo apt-get install can-utils`, or `bash .ci/setup`)")
    return path


def test_cansend_frames_reach_python_can(vcan_channel, fd_channel):
    cansend = _require("cansend")
    with open_bus(vcan_channel) as bus:
        subprocess.run([cansend, vcan_channel, "123#DEADBEEF"], check=True)
        subprocess.run([cansend, vcan_channel, "1F334455#R"], check=True)
        subprocess.run([cansend, fd_channel, "321##1" + "11" * 12], check=True)
        classic, remote, fd = recv_all(bus, 3)
    assert (classic.arbitration_id, bytes(classic.data), classic.is_extended_id) == (0x123, b"\xde\xad\xbe\xef", False)
    assert remote.is_remote_frame and remote.is_extended_id and remote.arbitration_id == 0x1F334455
    assert fd.is_fd and fd.bitrate_switch and bytes(fd.data) == b"\x11" * 12


def _read_until(proc: subprocess.Popen, pattern: str, deadline: float) -> str:
    """What candump printed until regex ``pattern`` matches or ``deadline`` (time.monotonic) passes."""
    out = b""
    while not re.search(pattern.encode(), out) and time.monotonic() < deadline:
        if select.select([proc.stdout], [], [], 0.1)[0]:
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                break
            out += chunk
    return out.decode()


def test_python_can_frames_appear_in_candump(fd_channel):
    candump = _require("candump")
    deadline = time.monotonic() + 30.0
    with subprocess.Popen([candump, "-L", fd_channel], stdout=subprocess.PIPE) as proc, open_bus(fd_channel) as bus:
        try:
            printed = ""
            while "7FF#" not in printed:  # candump is listening once the probe frame shows up
                assert time.monotonic() < deadline, "candump never printed the probe frame"
                bus.send(can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False))
                printed = _read_until(proc, "7FF#", time.monotonic() + 0.5)
            bus.send(can.Message(arbitration_id=0x0AB, data=b"\xca\xfe", is_extended_id=False))
            bus.send(can.Message(arbitration_id=0x12345678, data=bytes(20), is_fd=True, is_extended_id=True))
            printed = _read_until(proc, r"12345678##\S*\n", deadline)
        finally:
            proc.terminate()
    frames = [line.split()[-1] for line in printed.splitlines() if line.startswith("(")]
    assert frames[-2] == "0AB#CAFE"
    fd_id, fd_flags_and_data = frames[-1].split("##")
    assert fd_id == "12345678" and fd_flags_and_data[1:] == "00" * 20
    assert int(fd_flags_and_data[0], 16) & 0x1 == 0  # CANFD_BRS clear (the kernel may add CANFD_FDF, 0x4)


def test_timestamps_come_from_the_kernel_and_never_decrease(vcan_channel):
    with open_bus(vcan_channel) as a, open_bus(vcan_channel) as b:
        t_before_send = time.time()
        a.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
        time.sleep(0.3)  # the frame waits in the socket queue; its stamp is taken on arrival, not on recv()
        first = b.recv(RECV_TIMEOUT_S)
        t_after_recv = time.time()
        for k in range(50):
            a.send(can.Message(arbitration_id=0x11, data=bytes([k]), is_extended_id=False))
        burst = recv_all(b, 50)
    assert t_before_send <= first.timestamp <= t_after_recv - 0.25
    stamps = [first.timestamp] + [frame.timestamp for frame in burst]
    assert all(later >= earlier for earlier, later in zip(stamps, stamps[1:]))
    assert [frame.data[0] for frame in burst] == list(range(50))


def _delete_link(name: str) -> None:
    subprocess.run([shutil.which("ip") or "/usr/sbin/ip", "link", "delete", name], capture_output=True)


def test_ensure_vcan_creates_an_fd_interface_or_says_how(vcan_channel):
    name = "vcan7"
    _delete_link(name)
    if not probe(name).net_admin:
        with pytest.raises(VcanUnavailable, match=rf"sudo ip link add dev {name} type vcan"):
            ensure_vcan(name)
        return
    try:
        assert ensure_vcan(name) is True
        status = probe(name)
        assert status.ready and status.mtu == CANFD_MTU
        assert ensure_vcan(name) is False  # already there: nothing to do
    finally:
        _delete_link(name)
    assert not probe(name).present
