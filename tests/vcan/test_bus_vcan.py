"""open_bus and the bus face on a real SocketCAN vcan0: kernel receive filters, error messages and a
downed interface (run natively with vcan, or on this machine through the micro-VM:
tests/vm/run-in-vcan-vm .venv/bin/pytest -m vcan tests/vcan/test_bus_vcan.py)."""

import errno
import subprocess

import can
import pytest

from drivers.bus import BusMonitor, open_bus
from drivers.endpoint import Endpoint, interface_gone
from drivers.protocol import Codec, Msg, Receiver
from drivers.errors import DriverError

#: vcan tests are marked one way: through the vcan_channel fixture (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("vcan_channel")


def test_kernel_filters_pass_only_consumed_ids():
    codec = Codec()
    consumed = [codec.ids[Msg.VOLTAGE], codec.ids[Msg.HOST_COMMAND]]
    with open_bus("socketcan:vcan0", receive_ids=consumed) as plant, open_bus("socketcan:vcan0") as peer:
        for msg in (Msg.SENSORS, Msg.HEARTBEAT_PLANT, Msg.VOLTAGE):
            data = codec.encode_voltage(2, 5.0, -5.0) if msg is Msg.VOLTAGE else bytes(codec.message(msg).length)
            peer.send(can.Message(arbitration_id=codec.ids[msg], data=data, is_extended_id=False))
        peer.send(can.Message(arbitration_id=codec.ids[Msg.VOLTAGE], data=bytes(8), is_extended_id=True))
        frame = plant.recv(2.0)
        assert plant.recv(0.2) is None  # SENSORS, heartbeat and the extended frame never reached the socket
    monitor, receiver = BusMonitor(), Receiver(codec, (Msg.VOLTAGE, Msg.HOST_COMMAND))
    assert monitor.observe(frame)
    assert receiver.receive(frame.arbitration_id, frame.data) == (Msg.VOLTAGE, (2, 0, 5.0, -5.0))


def test_missing_interface_says_how_to_create_it():
    with pytest.raises(DriverError, match=r"ip link add dev vcan9 type vcan.*pmsm-bench doctor"):
        open_bus("socketcan:vcan9")


def test_a_send_that_meets_a_downed_vcan0_is_a_bus_failure_and_the_read_only_falls_silent():
    """Linux tells each socket once that its interface went down (ENETDOWN), to the next call: here the
    send takes it, so the read after it sees nothing — which is why a refused send latches BUS too."""
    failures = []
    with can.Bus(interface="socketcan", channel="vcan0") as bus:
        endpoint = Endpoint(bus, Codec(1), [Msg.VOLTAGE], on_bus_failure=failures.append)
        subprocess.run(["ip", "link", "set", "vcan0", "down"], check=True)
        try:
            assert endpoint.send(Msg.SENSORS, Codec(1).encode_sensors(0, 0.0, 0.0, 0.0, 0.0)) is False
            assert endpoint.recv(0.05) is None and endpoint.rx_errors == 0
            assert endpoint.send(Msg.SENSORS, Codec(1).encode_sensors(1, 0.0, 0.0, 0.0, 0.0)) is False
        finally:
            subprocess.run(["ip", "link", "set", "vcan0", "up"], check=True)
    assert endpoint.tx_errors == 2 and len(failures) == 2
    assert all(interface_gone(f) and f.__cause__.errno == errno.ENETDOWN for f in failures)
