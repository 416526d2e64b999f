"""Bus drivers: spec strings, receive filters on the virtual bus, clear open errors, BusMonitor."""

import errno
import socket

import can
import pytest

from drivers.bus import BusMonitor, BusSpec, open_bus, receive_filters
from drivers.protocol import Codec, Msg, Receiver
from drivers.errors import DriverError


@pytest.mark.parametrize(("spec", "expected"), [
    ("socketcan:vcan0", BusSpec("socketcan", "vcan0", None)),
    ("socketcan:can0@1000000", BusSpec("socketcan", "can0", 1_000_000)),
    ("virtual:bench", BusSpec("virtual", "bench", None)),
    ("pcan:PCAN_USBBUS1@500000", BusSpec("pcan", "PCAN_USBBUS1", 500_000)),
    ("kvaser:0@250000", BusSpec("kvaser", 0, 250_000)),
    ("virtual:7", BusSpec("virtual", "7", None)),
])
def test_parse_spec(spec, expected):
    assert BusSpec.parse(spec) == expected
    assert str(BusSpec.parse(spec)) == spec


@pytest.mark.parametrize(("spec", "message"), [
    ("vcan0", "INTERFACE:CHANNEL"),
    ("socketcan:", "INTERFACE:CHANNEL"),
    ("socketcan:can0@fast", "bit rate 'fast'"),
    ("socketcan:can0@0", "positive integer"),
    ("nosuchcan:x", "unknown python-can interface 'nosuchcan'"),
    ("udp_multicast:239.0.0.1", "not allowed"),
])
def test_bad_specs_name_the_problem(spec, message):
    with pytest.raises(DriverError, match=message):
        BusSpec.parse(spec)


def test_udp_multicast_refused_from_python_can_config(monkeypatch):
    monkeypatch.setattr(can, "rc", {"interface": "udp_multicast", "channel": "239.74.163.2"})
    with pytest.raises(DriverError, match="udp_multicast interface is not allowed"):
        open_bus(None)


def test_missing_python_can_config_is_explained(monkeypatch):
    monkeypatch.setattr(can, "rc", {})
    for name in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("HOME", "/nonexistent")
    monkeypatch.setattr(can.util, "CONFIG_FILES", [])
    with pytest.raises(DriverError, match="no CAN bus given"):
        open_bus(None)


def test_python_can_config_is_used_when_no_spec(monkeypatch):
    monkeypatch.setattr(can, "rc", {"interface": "virtual", "channel": "from-config"})
    with open_bus(None) as bus, can.Bus(interface="virtual", channel="from-config") as peer:
        peer.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        assert bus.recv(1.0).arbitration_id == 0x123


def test_receive_filters_keep_only_consumed_ids():
    codec = Codec()
    with open_bus("virtual:filters", receive_ids=[codec.ids[Msg.VOLTAGE]]) as plant, open_bus("virtual:filters") as ctrl:
        ctrl.send(can.Message(arbitration_id=codec.ids[Msg.HEARTBEAT_CTRL], data=bytes(4), is_extended_id=False))
        ctrl.send(can.Message(arbitration_id=codec.ids[Msg.VOLTAGE], data=codec.encode_voltage(3, 1.0, -1.0), is_extended_id=False))
        received = plant.recv(1.0)
        assert received.arbitration_id == codec.ids[Msg.VOLTAGE]
        assert plant.recv(0.05) is None
        assert Receiver(codec, [Msg.VOLTAGE]).receive(received.arbitration_id, received.data) == (Msg.VOLTAGE, (3, 0, 1.0, -1.0))


def test_receive_filters_validate_ids():
    assert receive_filters([]) is None
    assert receive_filters([0x22, 0x22, 0x21]) == [
        {"can_id": 0x21, "can_mask": 0x7FF, "extended": False},
        {"can_id": 0x22, "can_mask": 0x7FF, "extended": False},
    ]
    with pytest.raises(ValueError, match="11-bit"):
        receive_filters([0x800])


def _socketcan_errno():
    try:
        socket.socket(socket.PF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError as exc:
        return exc.errno
    return None


def test_socketcan_failure_points_to_doctor():
    # Without AF_CAN (this machine) or without the interface, the message says what to do.
    with pytest.raises(DriverError) as info:
        open_bus("socketcan:pmsmnone0")
    text = str(info.value)
    assert "socketcan:pmsmnone0" in text and "pmsm-bench doctor" in text
    if _socketcan_errno() == errno.EAFNOSUPPORT:
        assert "no SocketCAN" in text
    else:
        assert "ip link add dev pmsmnone0 type vcan" in text


def test_missing_vendor_library_is_a_bench_error():
    with pytest.raises(DriverError, match=r"cannot open pcan:PCAN_USBBUS1@500000: .*pmsm-bench doctor"):
        open_bus("pcan:PCAN_USBBUS1@500000")


def _error_frame(error_class, status=0):
    return can.Message(arbitration_id=error_class, data=bytes((0, status, 0, 0, 0, 0, 0, 0)), is_error_frame=True)


def test_bus_monitor_counts_and_tracks_state():
    monitor = BusMonitor()
    frames = [
        can.Message(arbitration_id=0x23, data=bytes(8), is_extended_id=False),
        can.Message(arbitration_id=0x23, is_remote_frame=True, is_extended_id=False),
        can.Message(arbitration_id=0x1234567, data=bytes(8), is_extended_id=True),
        _error_frame(0x004, 0x20),  # controller: TX passive
    ]
    assert [monitor.observe(m) for m in frames] == [True, False, False, False]
    assert monitor.state == "PASSIVE"
    monitor.observe(_error_frame(0x040))
    assert monitor.state == "ERROR"
    monitor.observe(_error_frame(0x100))
    assert monitor.state == "ACTIVE"
    assert monitor.snapshot() == {
        "state": "ACTIVE", "error_frames": 3, "remote_frames": 1, "foreign_frames": 1, "bus_off_events": 1,
    }


class _PassiveBus:
    state = can.BusState.PASSIVE


def test_bus_monitor_prefers_a_driver_reported_state():
    monitor = BusMonitor(_PassiveBus())
    monitor.observe(_error_frame(0x100))  # "restarted" frame says active, the driver says passive
    assert monitor.state == "PASSIVE"
    with open_bus("virtual:state") as bus:
        assert BusMonitor(bus).state == "ACTIVE"


def test_error_frames_travel_on_virtual_bus():
    with open_bus("virtual:errors") as rx, open_bus("virtual:errors") as tx:
        monitor = BusMonitor(rx)
        tx.send(_error_frame(0x040))
        assert not monitor.observe(rx.recv(1.0))
        assert monitor.state == "ERROR" and monitor.error_frames == 1


def test_serial_line_adapters_keep_their_baud_rate_in_the_channel():
    from drivers.bus import BusSpec

    spec = BusSpec.parse("slcan:/dev/ttyACM0@115200")
    assert spec.channel == "/dev/ttyACM0@115200" and spec.bitrate is None
    assert BusSpec.parse("pcan:PCAN_USBBUS1@500000").bitrate == 500000


def test_bus_options_are_typed_python_can_arguments():
    from drivers.bus import parse_bus_options

    assert parse_bus_options(["fd=true", "data_bitrate=2000000", "sjw_abr=1.5", "name=abc", 'app="x y"']) == {
        "fd": True, "data_bitrate": 2000000, "sjw_abr": 1.5, "name": "abc", "app": "x y"}
    for bad, message in (("fd", "use KEY=VALUE"), ("2x=1", "use KEY=VALUE"), ("can_filters=[]", "receive filters"),
                         ("channel=can1", "give it in --bus")):
        with pytest.raises(DriverError, match=message):
            parse_bus_options([bad])


def test_bus_options_reach_python_can():
    bus = open_bus("virtual:opts", options={"receive_own_messages": True})
    try:
        bus.send(can.Message(arbitration_id=0x12, data=b"\x01", is_extended_id=False))
        assert bus.recv(1.0).arbitration_id == 0x12  # only with receive_own_messages
    finally:
        bus.shutdown()


def test_a_bus_option_the_interface_would_ignore_is_refused_with_the_closest_name():
    with pytest.raises(DriverError, match=r"'receive_own_mesages'.*virtual interface takes no such argument.*"
                                          r"did you mean 'receive_own_messages'"):
        open_bus("virtual:opts-typo", options={"receive_own_mesages": True})
    # socketcan hands **kwargs only on to BusABC, which drops unknown keys: its set is exact, and checked
    from drivers.bus_options import check_bus_options, interface_parameters

    socketcan = interface_parameters("socketcan")
    assert socketcan.exact and {"local_loopback", "ignore_rx_error_frames", "fd", "bitrate"} <= socketcan.names
    with pytest.raises(DriverError, match="did you mean 'local_loopback'"):
        check_bus_options("socketcan", {"local_loopbak": False})
    check_bus_options("socketcan", {"fd": True, "local_loopback": False})
    # vector reads keys out of **kwargs itself (channel_index …): not knowable, so not refused
    assert not interface_parameters("vector").exact
    check_bus_options("vector", {"channel_index": 1})


@pytest.mark.parametrize("spec, module, needs", [
    ("slcan:/dev/ttyNOPE0@115200", "serial", "pyserial: pip install 'pmsm-bench[slcan]'"),
    ("gs_usb:0", "usb", "gs-usb and pyusb: pip install 'pmsm-bench[gs_usb]'"),
    ("kvaser:0", "canlib", "Kvaser's CANlib"),
])
def test_a_missing_adapter_package_is_named_with_how_to_install_it(spec, module, needs):
    import importlib.util

    if importlib.util.find_spec(module) is not None:
        pytest.skip(f"{module} is installed here: the adapter itself is missing instead")
    with pytest.raises(DriverError) as info:
        open_bus(spec)
    assert needs in str(info.value) and "NameError" not in str(info.value)
