"""Codec: round trips of every message, fast path byte-identical to cantools, errors by kind."""

import functools
import math

import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.e2e import protect
from drivers.protocol import Codec, Command, FrameCounters, FrameError, Msg, NodeState, Receiver, frame_id

CODEC = Codec()


@functools.cache
def codec_of_node(node_id: int) -> Codec:
    """One shared Codec per node ID (for tests that do not depend on its send counters)."""
    return Codec(node_id=node_id)
SENSORS_FIELDS = ("seq", "i_a", "i_b", "theta_e", "omega_m")
VOLTAGE_FIELDS = ("seq_echo", "counter", "u_alpha", "u_beta")


def _raw_range(signal):
    if signal.is_signed:
        return -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    return 0, (1 << signal.length) - 1


def signal_values(signal):
    """In-range physical values of a DBC signal: grid points, or the enumeration's members."""
    if signal.choices:
        return st.sampled_from(sorted(int(v) for v in signal.choices))
    lo, hi = _raw_range(signal)
    lo = max(lo, math.ceil((signal.minimum - signal.offset) / signal.scale - 1e-9))
    hi = min(hi, math.floor((signal.maximum - signal.offset) / signal.scale + 1e-9))
    return st.integers(lo, hi).map(lambda raw: raw * signal.scale + signal.offset)


def off_grid_values(signal):
    """Any float within the DBC range (not only grid points)."""
    return st.floats(signal.minimum, signal.maximum, allow_nan=False)


def _application_signals(msg, page=None):
    message = CODEC.message(msg)
    return [
        s for s in message.signals
        if s.name not in ("crc", "counter", "page") and (page is None or not s.multiplexer_ids or page in s.multiplexer_ids)
    ]


def _pages(msg):
    page = [s for s in CODEC.message(msg).signals if s.name == "page"]
    return sorted(int(v) for v in page[0].choices) if page else [None]


CASES = [(msg, page) for msg in Msg for page in _pages(msg)]


@pytest.mark.parametrize(("msg", "page"), CASES, ids=[f"{m.name}-{p}" for m, p in CASES])
@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])  # a Codec per example: ms, more under load
@given(data=st.data())
def test_every_message_round_trips(msg, page, data):
    codec = codec_of_node(data.draw(st.integers(0, 63)))
    signals = {s.name: data.draw(signal_values(s), label=s.name) for s in _application_signals(msg, page)}
    if page is not None:
        signals["page"] = page
    frame = codec.encode(msg, signals)
    decoded = codec.decode(msg, frame)
    assert len(frame) == codec.message(msg).length
    for name, value in signals.items():
        assert decoded[name] == pytest.approx(value, abs=1e-9), name


@given(st.data())
def test_sensors_fast_path_byte_identical_to_cantools(data):
    message = CODEC.message(Msg.SENSORS)
    values = {name: data.draw(off_grid_values(message.get_signal_by_name(name)), label=name) for name in SENSORS_FIELDS[1:]}
    values["seq"] = data.draw(st.integers(0, 15))
    fast = CODEC.encode_sensors(*(values[name] for name in SENSORS_FIELDS))
    reference = protect(CODEC.ids[Msg.SENSORS], message.encode({"crc": 0, **values}, strict=True), width=16)
    assert fast == reference
    expected = message.decode(reference, decode_choices=False)
    assert CODEC.decode_sensors(fast) == tuple(expected[name] for name in SENSORS_FIELDS)


@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])  # builds a Codec per example
@given(st.data())
def test_voltage_fast_path_byte_identical_to_cantools(data):
    codec = Codec(node_id=data.draw(st.integers(0, 63)))
    message = codec.message(Msg.VOLTAGE)
    values = {name: data.draw(off_grid_values(message.get_signal_by_name(name)), label=name) for name in ("u_alpha", "u_beta")}
    values["seq_echo"] = data.draw(st.integers(0, 15))
    sent_before = data.draw(st.integers(0, 20))
    for _ in range(sent_before):
        codec.encode_voltage(0, 0.0, 0.0)
    values["counter"] = sent_before % 16
    challenge = data.draw(st.integers(0, 0xFFFF), label="challenge")
    fast = codec.encode_voltage(values["seq_echo"], values["u_alpha"], values["u_beta"], challenge)
    reference = protect(codec.ids[Msg.VOLTAGE], message.encode({"crc": 0, **values}, strict=True), challenge,
                        width=16, challenge_width=16)
    assert fast == reference
    expected = message.decode(reference, decode_choices=False)
    codec.voltage_challenges[values["seq_echo"]] = challenge
    assert codec.decode_voltage(fast) == tuple(expected[name] for name in VOLTAGE_FIELDS)
    codec.voltage_challenges[values["seq_echo"]] = challenge ^ 1  # an answer to another SENSORS frame
    with pytest.raises(FrameError) as info:
        codec.decode_voltage(fast)
    assert info.value.kind == "crc"


@settings(deadline=None)  # 516 ms for one example at load 5+ on 2 cores (house rule: hypothesis without deadlines)
@given(st.data())
def test_fast_path_rejects_only_what_cantools_rejects(data):
    message = CODEC.message(Msg.SENSORS)
    name = data.draw(st.sampled_from(("i_a", "i_b", "omega_m")))
    signal = message.get_signal_by_name(name)
    value = data.draw(st.floats(-4 * abs(signal.minimum), 4 * signal.maximum, allow_nan=False))
    values = {"seq": 1, "i_a": 0.0, "i_b": 0.0, "theta_e": 0.0, "omega_m": 0.0, name: value}
    try:
        fast = CODEC.encode_sensors(*(values[n] for n in SENSORS_FIELDS))
    except FrameError as exc:
        assert (exc.kind, exc.signal) == ("range", name)
        with pytest.raises(cantools.database.EncodeError):
            message.encode({"crc": 0, **values}, strict=True)
    else:
        assert fast == protect(CODEC.ids[Msg.SENSORS], message.encode({"crc": 0, **values}, strict=False), width=16)


@given(st.floats(-100.0, 100.0, allow_nan=False))
def test_theta_is_wrapped_not_rejected(theta_e):
    _, _, _, decoded, _ = CODEC.decode_sensors(CODEC.encode_sensors(0, 0.0, 0.0, theta_e, 0.0))
    assert 0.0 <= decoded < 2 * math.pi
    error = math.remainder(decoded - theta_e, 2 * math.pi)
    assert abs(error) <= math.pi / 1024 + 1e-12  # half an LSB of 2*pi/1024


@given(st.integers(0, 10**6))
def test_seq_is_sent_modulo_16(seq):
    assert CODEC.decode_sensors(CODEC.encode_sensors(seq, 0.0, 0.0, 0.0, 0.0))[0] == seq % 16


def test_resolution_of_hot_signals():
    _, i_a, i_b, theta_e, omega_m = CODEC.decode_sensors(CODEC.encode_sensors(3, 9.124, -9.131, 1.0, 157.0749))
    assert (i_a, i_b, omega_m) == pytest.approx((9.12, -9.14, 157.125), abs=1e-12)  # LSBs 20 mA, 0.125 rad/s
    assert theta_e == pytest.approx(1.0, abs=math.pi / 1024)  # half an LSB of 2*pi/1024
    _, _, u_alpha, u_beta = CODEC.decode_voltage(CODEC.encode_voltage(3, 311.769, -311.769))
    assert (u_alpha, u_beta) == pytest.approx((311.76, -311.76))


def test_numpy_scalars_encode_like_python_numbers():
    np = pytest.importorskip("numpy")
    plain = CODEC.encode_sensors(3, 1.0, 2.0, 1.0, 3.0)
    assert CODEC.encode_sensors(np.int64(3), np.float64(1.0), np.float32(2.0), np.float64(1.0), np.float64(3.0)) == plain
    with pytest.raises(TypeError):
        CODEC.encode_sensors(3.0, 1.0, 2.0, 1.0, 3.0)  # a float period number is a bug, not a value to truncate


def test_voltage_counter_rolls_per_encode():
    codec = Codec()
    counters = [codec.decode_voltage(codec.encode_voltage(0, 0.0, 0.0))[1] for _ in range(20)]
    assert counters == [k % 16 for k in range(20)]


@pytest.mark.parametrize("position", range(1, 5))
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_sensor_value_raises_nan(position, bad):
    values = [7, 0.0, 0.0, 0.0, 0.0]
    values[position] = bad
    with pytest.raises(FrameError) as info:
        CODEC.encode_sensors(*values)
    assert (info.value.kind, info.value.signal) == ("nan", SENSORS_FIELDS[position])
    assert "0x023" in str(info.value)


@pytest.mark.parametrize(("u_alpha", "u_beta", "kind", "signal"), [
    (math.nan, 0.0, "nan", "u_alpha"), (0.0, 700.0, "range", "u_beta"), (-656.0, 0.0, "range", "u_alpha"),
])
def test_bad_voltage_raises_and_does_not_consume_a_counter(u_alpha, u_beta, kind, signal):
    codec = Codec()
    with pytest.raises(FrameError) as info:
        codec.encode_voltage(0, u_alpha, u_beta)
    assert (info.value.kind, info.value.signal) == (kind, signal)
    assert codec.decode_voltage(codec.encode_voltage(0, 0.0, 0.0))[1] == 0


def test_generic_encode_errors():
    codec = Codec()
    with pytest.raises(FrameError) as info:
        codec.encode(Msg.HEARTBEAT_PLANT, {"state": 9, "faults": 0, "command_counter": 0})
    assert (info.value.kind, info.value.signal) == ("range", "state")
    with pytest.raises(FrameError, match="non-finite") as info:
        codec.encode(Msg.HOST_COMMAND, {"command": Command.SET_SPEED, "controller": 0, "omega_m_ref": math.nan})
    assert info.value.kind == "nan"
    with pytest.raises(ValueError, match="set by the codec"):
        codec.encode(Msg.HEARTBEAT_PLANT, {"state": 1, "faults": 0, "command_counter": 0, "counter": 3})
    with pytest.raises(ValueError, match="no signal 'speed'"):
        codec.encode(Msg.HEARTBEAT_PLANT, {"state": 1, "faults": 0, "command_counter": 0, "speed": 3})
    with pytest.raises(ValueError, match="HEARTBEAT_PLANT"):
        codec.encode(Msg.HEARTBEAT_PLANT, {"state": 1})
    with pytest.raises(ValueError, match="missing signals"):
        codec.encode_page(Msg.PLANT_STATUS, 0, {"state": 1})
    with pytest.raises(ValueError, match="give its 'page'"):
        codec.encode(Msg.PLANT_STATUS, {"state": 1, "faults": 0, "u_dc": 540.0, "tau_load": 0.0})
    with pytest.raises(ValueError, match=r"not on this page \['rx_crc'\]"):
        codec.encode(Msg.PLANT_STATUS, {"page": 0, "state": 1, "faults": 0, "u_dc": 540.0, "tau_load": 0.0, "rx_crc": 1})
    with pytest.raises(FrameError, match=r"page: 9 outside \[0, 3\]") as info:
        codec.encode(Msg.PLANT_STATUS, {"page": 9})
    assert info.value.signal == "page"
    with pytest.raises(FrameError, match="not one of") as info:
        codec.encode(Msg.HOST_COMMAND, {"command": 2.5, "controller": 0, "omega_m_ref": 0.0})
    with pytest.raises(TypeError, match="expected a number"):
        codec.encode(Msg.HEARTBEAT_PLANT, {"state": "RUNNING", "faults": 0, "command_counter": 0})


def test_encode_page_takes_a_pages_signals_from_a_superset():
    codec = Codec()
    counters = FrameCounters()
    counters.crc, counters.lost, counters.unknown_id = 3, 70000, 2
    decoded = [codec.decode(Msg.CTRL_STATUS, codec.encode_page(Msg.CTRL_STATUS, page, counters.status_signals())) for page in (1, 2, 3)]
    assert decoded[0]["rx_crc"] == 3
    assert decoded[1]["rx_unknown_id"] == 2
    assert decoded[2]["rx_lost"] == 65535  # saturated
    assert codec.page_signals(Msg.CTRL_STATUS, 4) == ("controller", "omega_m_ref")


def _valid(msg, data, codec=CODEC):
    """`data` with a correct CRC for `msg` of `codec`."""
    return protect(codec.ids[msg], data, width=codec.crc_bits[msg])


@pytest.mark.parametrize(("msg", "data", "kind"), [
    (Msg.SENSORS, bytes(7), "dlc"),
    (Msg.VOLTAGE, bytes(6), "dlc"),  # the length before the CRC-16
    (Msg.SENSORS, bytes(8), "crc"),
    (Msg.HEARTBEAT_CTRL, _valid(Msg.HEARTBEAT_CTRL, bytes((0, 0x70, 0, 0))), "range"),  # state 7
    (Msg.HOST_COMMAND, _valid(Msg.HOST_COMMAND, bytes(6)), "range"),  # command 0
    (Msg.PLANT_STATUS, _valid(Msg.PLANT_STATUS, bytes((0, 0xF0, 0, 0, 0, 0, 0, 0))), "decode"),  # page 15
])
def test_decode_errors_by_kind(msg, data, kind):
    with pytest.raises(FrameError) as info:
        if msg is Msg.SENSORS:
            CODEC.decode_sensors(data)
        elif msg is Msg.VOLTAGE:
            CODEC.decode_voltage(data)
        else:
            CODEC.decode(msg, data)
    assert info.value.kind == kind
    assert info.value.frame_id == CODEC.ids[msg]


def test_frame_of_another_node_fails_crc():
    other = Codec(node_id=2)
    with pytest.raises(FrameError) as info:
        CODEC.decode_voltage(other.encode_voltage(1, 10.0, 10.0))
    assert info.value.kind == "crc"


def test_receiver_classifies_a_stream():
    plant_rx = Receiver(CODEC, consumes=(Msg.VOLTAGE, Msg.HOST_COMMAND))
    controller = Codec()
    frames = [controller.encode_voltage(k, 1.0, 2.0) for k in range(6)]
    sequence = [frames[0], frames[1], frames[1], frames[4], bytes(8), frames[5][:6], CODEC.encode_sensors(0, 0, 0, 0, 0)]
    ids = [CODEC.ids[Msg.VOLTAGE]] * 6 + [CODEC.ids[Msg.SENSORS]]
    results = [plant_rx.receive(fid, data) for fid, data in zip(ids, sequence)]
    assert [r is not None for r in results] == [True, True, False, True, False, False, False]
    assert results[3] == (Msg.VOLTAGE, (4, 4, 1.0, 2.0))
    counts = plant_rx.counters.as_dict()
    assert {k: v for k, v in counts.items() if v} == {"ok": 3, "counter": 1, "lost": 2, "crc": 1, "dlc": 1, "unknown_id": 1}
    assert plant_rx.counters.received == len(sequence)


def test_host_commands_continue_the_nodes_count_and_a_captured_one_replayed_is_rejected():
    # Each `pmsm-bench enable` is a new process: it takes the counter the node announces in its heartbeat.
    controller_rx = Receiver(CODEC, consumes=(Msg.HOST_COMMAND,))
    sent = []
    for command in (Command.ENABLE, Command.CLEAR_FAULT, Command.DISABLE):
        host = Codec()
        host.set_tx_counter(Msg.HOST_COMMAND, controller_rx.command_counter())
        frame = host.encode(Msg.HOST_COMMAND, {"command": command, "controller": 0, "omega_m_ref": 0.0})
        msg, values = controller_rx.receive(CODEC.ids[Msg.HOST_COMMAND], frame)
        assert values["command"] == command
        sent.append(frame)
    assert controller_rx.command_counter() == 3
    for frame in sent:  # issue #20: a captured CLEAR (or any command) replayed is not carried out again
        assert controller_rx.receive(CODEC.ids[Msg.HOST_COMMAND], frame) is None
    assert controller_rx.counters.counter == 3
    fresh_process = Codec().encode(Msg.HOST_COMMAND, {"command": Command.ENABLE, "controller": 0, "omega_m_ref": 0.0})
    assert controller_rx.receive(CODEC.ids[Msg.HOST_COMMAND], fresh_process) is None  # counter 0 again


@pytest.mark.parametrize("node", range(64))
@pytest.mark.parametrize("fill", [0x00, 0xFF])
def test_stuck_frame_is_never_accepted_twice(node, fill):
    # An 8-bit CRC passes a constant frame for about 1 ID in 256; the frozen counter catches the rest.
    codec = Codec(node_id=node)
    cyclic = [msg for msg in Msg if codec.is_cyclic(msg)]
    receiver = Receiver(codec, consumes=cyclic)
    for msg in cyclic:
        stuck = bytes([fill]) * codec.message(msg).length
        receiver.receive(codec.ids[msg], stuck)
        receiver.receive(codec.ids[msg], stuck)
    assert receiver.counters.ok <= 1 if node != 1 else receiver.counters.ok == 0


def test_decoded_enums_are_plain_ints():
    frame = CODEC.encode(Msg.HEARTBEAT_PLANT, {"state": NodeState.RUNNING, "faults": 0, "command_counter": 0})
    state = CODEC.decode(Msg.HEARTBEAT_PLANT, frame)["state"]
    assert type(state) is int and NodeState(state) is NodeState.RUNNING


def test_codec_ids_follow_node_id():
    codec = Codec(node_id=5)
    assert codec.ids == {msg: frame_id(5, msg) for msg in Msg}
    assert codec.msg_of_id(5 << 5 | 3) is Msg.SENSORS
    assert codec.msg_of_id(0x023) is None
