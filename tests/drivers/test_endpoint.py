"""One bus face for both nodes: counted sends and reads, the bus-failure callback, slow frames with DBC
page counts and cycle times, and the bus-load meter."""

import errno
import itertools
import os

import can
import pytest

from drivers.busload import FRAME_BITS, BusLoadMeter, frame_bits_worst_case
from drivers.endpoint import Endpoint, SlowFrames, page_count
from drivers.protocol import Codec, Msg

_channels = itertools.count()


@pytest.fixture
def buses():
    name = f"endpoint-test-{next(_channels)}"
    made = [can.Bus(interface="virtual", channel=name) for _ in range(2)]
    yield made
    for bus in made:
        bus.shutdown()


def os_error(code: int) -> OSError:
    """The OSError python-can's socketcan bus raises its CanOperationError from."""
    return OSError(code, os.strerror(code))


class Refusing:
    """A bus whose every send and read fails the way python-can's socketcan bus does on a downed interface."""

    def send(self, msg, timeout=None):
        raise can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN) from os_error(errno.ENETDOWN)

    def recv(self, timeout=None):
        raise can.CanOperationError("Failed to receive: Network is down", errno.ENETDOWN) from os_error(errno.ENETDOWN)


class Congested:
    """A bus whose transmit queue stays full: python-can's socketcan send after its timeout (no errno),
    or a kernel queue that refuses the frame (ENOBUFS)."""

    def __init__(self, code):
        self.code = code

    def send(self, msg, timeout=None):
        cause = os_error(self.code) if self.code is not None else None
        raise can.CanOperationError("Transmit buffer full", self.code) from cause

    def recv(self, timeout=None):
        return None


def status_values(state=2, faults=0):
    values = {f"rx_{k}": 0 for k in ("dlc", "crc", "counter", "range", "nan", "unknown_id", "decode", "seq", "lost")}
    return {**values, "state": state, "faults": faults, "u_dc": 540.0, "tau_load": 0.0}


def test_page_counts_come_from_the_dbc():
    codec = Codec(1)
    assert page_count(codec, Msg.PLANT_STATUS) == 4 and page_count(codec, Msg.CTRL_STATUS) == 5


def test_sends_count_frames_and_bits_and_reads_hand_frames_over(buses):
    mine, peer = buses
    codec = Codec(1)
    endpoint = Endpoint(mine, codec, [Msg.VOLTAGE], on_bus_failure=pytest.fail)
    assert endpoint.send(Msg.SENSORS, codec.encode_sensors(0, 1.0, -1.0, 0.5, 10.0))
    assert endpoint.frames_tx == 1 and endpoint.tx_errors == 0 and endpoint.meter.bits == FRAME_BITS[8]
    assert peer.recv(1.0).arbitration_id == codec.ids[Msg.SENSORS]
    peer_codec = Codec(1)
    for seq in range(3):
        peer.send(can.Message(arbitration_id=codec.ids[Msg.VOLTAGE], is_extended_id=False,
                              data=peer_codec.encode_voltage(seq, 1.0, 2.0)))
    seen = []
    assert endpoint.drain(lambda frame: seen.append(frame) or len(seen) == 2, 1.0) is True  # stops at True
    assert len(seen) == 2
    assert endpoint.drain(seen.append) is False and len(seen) == 3
    assert endpoint.recv(0.0) is None


def test_a_downed_interface_is_a_bus_failure_on_every_refused_read_and_send():
    failures = []
    endpoint = Endpoint(Refusing(), Codec(1), [Msg.VOLTAGE], on_bus_failure=failures.append)
    assert endpoint.send(Msg.VOLTAGE, bytes(6)) is False
    assert endpoint.tx_errors == 1 and endpoint.frames_tx == 0 and len(failures) == 1
    assert endpoint.recv(0.0) is None and endpoint.drain(pytest.fail, 0.001) is False
    assert endpoint.rx_errors == 2 and len(failures) == 3
    assert all(f.error_code == errno.ENETDOWN and "Network is down" in str(f) for f in failures)


@pytest.mark.parametrize("code", [errno.ENODEV, errno.ENXIO])
def test_a_send_to_a_vanished_interface_is_a_bus_failure(code):
    class Gone(Refusing):
        def send(self, msg, timeout=None):
            raise can.CanOperationError("Failed to transmit: No such device", code) from os_error(code)

    failures = []
    endpoint = Endpoint(Gone(), Codec(1), [], on_bus_failure=failures.append)
    assert endpoint.send(Msg.VOLTAGE, bytes(6)) is False
    assert [f.error_code for f in failures] == [code]


def test_a_vendor_error_code_that_looks_like_an_errno_is_no_bus_failure():
    """An interface's own error codes (PCAN, Kvaser …) are not errnos: 100 from them is not ENETDOWN."""
    class Vendor(Congested):
        def send(self, msg, timeout=None):
            raise can.CanOperationError("the driver refused the frame", errno.ENETDOWN)

    endpoint = Endpoint(Vendor(None), Codec(1), [], on_bus_failure=pytest.fail)
    assert endpoint.send(Msg.VOLTAGE, bytes(6)) is False and endpoint.tx_errors == 1


@pytest.mark.parametrize("code", [None, errno.ENOBUFS])
def test_a_full_transmit_queue_is_counted_not_a_bus_failure(code):
    endpoint = Endpoint(Congested(code), Codec(1), [], on_bus_failure=pytest.fail)
    assert endpoint.send(Msg.VOLTAGE, bytes(6)) is False and endpoint.send(Msg.VOLTAGE, bytes(6)) is False
    assert endpoint.tx_errors == 2 and endpoint.frames_tx == 0


def test_slow_frames_on_a_tick_clock_keep_the_dbc_rates_and_round_robin(buses):
    mine, peer = buses
    codec = Codec(1)
    endpoint = Endpoint(mine, codec, [], on_bus_failure=pytest.fail)
    slow = SlowFrames(endpoint, Msg.PLANT_STATUS, Msg.HEARTBEAT_PLANT, status_values, tick_s=1e-3)
    assert (slow.status_period, slow.heartbeat_period) == (20, 100)  # 20 ms and 100 ms at 1 kHz
    for tick in range(200):
        slow.service(tick)
    frames = []
    msg = peer.recv(0.0)
    while msg is not None:
        frames.append(msg)
        msg = peer.recv(0.0)
    status = [codec.decode(Msg.PLANT_STATUS, f.data)["page"] for f in frames if f.arbitration_id == codec.ids[Msg.PLANT_STATUS]]
    beats = [f for f in frames if f.arbitration_id == codec.ids[Msg.HEARTBEAT_PLANT]]
    assert status == [0, 1, 2, 3] * 2 + [0, 1] and len(beats) == 2


def test_flush_sends_every_page_then_a_heartbeat_and_a_bad_value_is_a_tx_error(buses):
    mine, peer = buses
    codec = Codec(1)
    endpoint = Endpoint(mine, codec, [], on_bus_failure=pytest.fail)
    values = status_values(state=4)
    slow = SlowFrames(endpoint, Msg.PLANT_STATUS, Msg.HEARTBEAT_PLANT, lambda: values)
    slow.flush()
    ids = [peer.recv(1.0).arbitration_id for _ in range(5)]
    assert ids == [codec.ids[Msg.PLANT_STATUS]] * 4 + [codec.ids[Msg.HEARTBEAT_PLANT]]
    values["u_dc"] = float("nan")
    slow.send_page(0)
    assert endpoint.tx_errors == 1 and peer.recv(0.0) is None


def test_the_bus_load_meter_divides_the_bits_of_a_window_by_bitrate_and_window():
    t = [0.0]
    meter = BusLoadMeter(bitrate=1_000_000, clock=lambda: t[0])
    for _ in range(1000):
        meter.count(8)
        meter.count(6)
    t[0] = 1.0
    assert meter.update() == pytest.approx((135 + 115) * 1000 / 1e6)
    assert FRAME_BITS == tuple(frame_bits_worst_case(n) for n in range(9))
    meter.count(8)
    assert meter.update(window_s=1e-3) == pytest.approx(135 / 1e6 / 1e-3)
