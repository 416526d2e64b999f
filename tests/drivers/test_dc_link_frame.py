"""DC_LINK: the measured DC-link voltage on the bus, once per control period before SENSORS, only where the plant's
u_dc is not constant; the default traffic (and its bus load) is what it was."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.busload import bench_traffic, bus_load
from drivers.frames import FrameError
from drivers.protocol import Codec, Msg, Receiver, frame_id
from hil.config.plant import node_cfg_from_scenario
from hil.config.scenario import load_scenario
from plant_emulator.node import PlantNode


def test_dc_link_frame_layout_and_golden_bytes():
    codec = Codec(1)
    assert codec.ids[Msg.DC_LINK] == frame_id(1, Msg.DC_LINK) == 0x026
    assert codec.message(Msg.DC_LINK).length == 5 and codec.crc_bits[Msg.DC_LINK] == 16
    assert codec.send_kind(Msg.DC_LINK) == "period" and not codec.is_fd[Msg.DC_LINK]
    assert codec.encode_dc_link(540.0).hex() == "42a8007869"
    assert codec.encode_dc_link(540.0).hex() != "42a8007869"  # the counter moved on
    assert Codec(1, fd=True).ids[Msg.DC_LINK] == 0x026  # a classic frame in the FD profile too, like the status pages


@settings(max_examples=200, deadline=None)
@given(u_dc=st.floats(0.0, 1310.7), node=st.integers(0, 63), sent_before=st.integers(0, 20))
def test_dc_link_round_trips_and_matches_cantools(u_dc, node, sent_before):
    plant = Codec(node)
    for _ in range(sent_before):
        plant.encode_dc_link(1.0)
    data = plant.encode_dc_link(u_dc)
    counter, got = Codec(node).decode_dc_link(data)
    assert counter == sent_before % 16 and abs(got - u_dc) <= 0.01 + 1e-9
    assert Codec(node).decode(Msg.DC_LINK, data) == {"counter": counter, "u_dc": pytest.approx(got)}


def test_a_corrupt_or_out_of_range_dc_link_is_refused():
    codec = Codec(1)
    data = bytearray(codec.encode_dc_link(540.0))
    data[3] ^= 1
    with pytest.raises(FrameError) as info:
        codec.decode_dc_link(data)
    assert info.value.kind == "crc"
    for bad, kind in ((-1.0, "range"), (1311.0, "range"), (float("nan"), "nan")):
        with pytest.raises(FrameError) as info:
            codec.encode_dc_link(bad)
        assert info.value.kind == kind
    receiver = Receiver(Codec(1), (Msg.DC_LINK,))
    sender = Codec(1)
    assert receiver.receive(0x026, sender.encode_dc_link(500.0)) == (Msg.DC_LINK, (0, 500.0))
    assert receiver.receive(0x026, bytes(data)) is None and receiver.counters.crc == 1


def test_the_default_traffic_has_no_dc_link_and_its_load_is_unchanged():
    assert "DC_LINK" not in {flow.name for flow in bench_traffic(1e-3)}
    assert bus_load(bench_traffic(1e-3)).bits_per_s == pytest.approx(286_550, abs=1e-6)  # docs/protocol.md's 28.7 %
    with_link = bus_load(bench_traffic(1e-3, dc_link=True)).bits_per_s
    assert with_link - 286_550 == pytest.approx(105_000, abs=1e-6)  # 5 bytes: C(5) = 10·5 + 55 = 105 bits per period


def frames_sent(tmp_path, overrides: dict) -> list[int]:
    """The frame IDs a plant node sends over three control periods (sample_and_send + advance)."""
    scenario = load_scenario("scenarios/speed-step.toml", overrides)
    channel = f"dc-link-frame-{tmp_path.name}-{len(overrides)}"
    bus, listener = can.Bus(interface="virtual", channel=channel), can.Bus(interface="virtual", channel=channel)
    try:
        node = PlantNode(bus, scenario.plant, node_cfg_from_scenario(scenario))
        for _ in range(3):
            node.sample_and_send()
            node.integrate(1e-3)
        ids = []
        while (msg := listener.recv(timeout=0.0)) is not None:
            ids.append(msg.arbitration_id)
        return ids
    finally:
        bus.shutdown()
        listener.shutdown()


def test_the_plant_sends_dc_link_before_each_sensors_only_where_u_dc_varies(tmp_path):
    sensors, dc_link = 0x023, 0x026
    assert frames_sent(tmp_path, {}) == [sensors] * 3
    assert frames_sent(tmp_path, {"plant.dc_link.capacitance_f": 1e-3}) == [dc_link, sensors] * 3
    drift = {"plant.drift.u_dc": {"factor": 0.9, "t_end": 0.1}}
    assert frames_sent(tmp_path, drift) == [dc_link, sensors] * 3
