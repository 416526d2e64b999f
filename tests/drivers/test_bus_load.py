"""Bus-load accounting and the two protocol benchmarks' JSON."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from drivers.busload import (
    BusLoadWarning,
    Flow,
    bench_traffic,
    bus_load,
    check_bench_load,
    frame_bits_worst_case,
)

ROOT = Path(__file__).resolve().parents[2]


def test_worst_case_frame_bits():
    # 8n + 47 + floor((33 + 8n)/4) for 11-bit IDs: the textbook 135 bits for 8 bytes, 55 for 0 bytes
    assert [frame_bits_worst_case(n) for n in (0, 1, 4, 8)] == [55, 65, 95, 135]
    assert frame_bits_worst_case(8, extended_id=True) == 160
    with pytest.raises(ValueError, match="DLC"):
        frame_bits_worst_case(9)


def test_the_dbc_says_host_command_is_event_sent_and_every_other_message_cyclic():
    import cantools

    from drivers.protocol import Codec, Msg

    db = cantools.database.load_file(str(ROOT / "drivers" / "pmsm_bench.dbc"))
    host = db.get_message_by_name("HOST_COMMAND")
    assert host.send_type == "SpontaneousWithDelay" and host.cycle_time is None  # Vector tools: not cyclic
    assert host.dbc.attributes["GenMsgDelayTime"].value == 100
    assert all(m.send_type == "Cyclic" and m.cycle_time for m in db.messages if m.name != "HOST_COMMAND")
    codec = Codec()
    assert codec.min_spacing_s(Msg.HOST_COMMAND) == 0.1 and codec.cycle_time_s(Msg.HEARTBEAT_CTRL) == 0.1
    with pytest.raises(ValueError, match="HOST_COMMAND is event-sent.*GenMsgDelayTime"):
        codec.cycle_time_s(Msg.HOST_COMMAND)
    assert {flow.name: flow.rate_hz for flow in bench_traffic(1e-3)}["HOST_COMMAND"] == 10.0  # at most, budgeted


def test_bench_traffic_at_1khz_meets_goal():
    flows = {flow.name: flow for flow in bench_traffic(1e-3)}
    assert (flows["SENSORS"].dlc, flows["SENSORS"].rate_hz) == (8, 1000.0)
    assert (flows["VOLTAGE"].dlc, flows["VOLTAGE"].rate_hz) == (8, 1000.0)  # 6 before the CRC-16
    assert flows["PLANT_STATUS"].rate_hz == flows["CTRL_STATUS"].rate_hz == 50.0
    assert flows["HEARTBEAT_PLANT"].rate_hz == 10.0
    result = bus_load(flows.values())
    # (135 + 135) bits per ms + 16 550 bit/s of slow frames (HOST_COMMAND 6 bytes)
    assert result.load == pytest.approx(0.28655)
    assert result.load <= 0.30 and result.warning is None


def test_load_scales_with_control_rate_and_warns():
    result = bus_load(bench_traffic(1e-4))
    assert result.load == pytest.approx(2.71655)
    assert "272 %" in result.warning and "70 %" in result.warning
    with pytest.warns(BusLoadWarning, match="exceeds 70 %"):
        check_bench_load(1e-4)


def test_bitrate_divides_load():
    flows = [Flow("x", 8, 1000.0)]
    assert bus_load(flows, 500_000).load == pytest.approx(2 * bus_load(flows).load)
    with pytest.raises(ValueError, match="bit rate"):
        bus_load(flows, 0)


@pytest.mark.parametrize(("script", "keys"), [
    ("bench/bus_load.py", {"bus_load_1khz", "bus_load_10khz"}),
    ("bench/codec.py", {"encode_us", "decode_us"}),
])
def test_benchmarks_print_their_keys(script, keys):
    args = [sys.executable, str(ROOT / script)] + (["--number", "50"] if "codec" in script else [])
    report = json.loads(subprocess.run(args, capture_output=True, text=True, check=True).stdout)
    assert keys <= set(report)
    if "codec" in script:
        assert {"SENSORS", "VOLTAGE"} <= set(report["encode_us"]) and {"SENSORS", "VOLTAGE"} <= set(report["decode_us"])
        assert all(v > 0 for v in report["encode_us"].values())
    else:
        assert report["bus_load_1khz"] == pytest.approx(0.28655)
