"""The DBC file: every message present, E2E layout, IDs, enums mirrored in drivers.protocol."""

import re
import subprocess
import sys

import pytest

from drivers.protocol import (
    DBC_PATH,
    NODE_ID_MAX,
    Codec,
    Command,
    ControllerKind,
    FD_MESSAGES,
    Fault,
    Msg,
    NodeState,
    frame_id,
    load_database,
)
from drivers.errors import DbcError, NodeIdError


def test_cantools_dump_lists_every_message():
    out = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(DBC_PATH)], capture_output=True, text=True, check=True
    ).stdout
    dumped = re.findall(r"^\s+Name:\s+(\w+)$", out, flags=re.M)
    assert sorted(dumped) == sorted([m.name for m in Msg] + [name for name, _ in FD_MESSAGES.values()])


def test_dbc_ids_are_node_1_and_msg_values():
    db = load_database()
    classic = {m.name: m.frame_id for m in db.messages if not m.is_fd}
    fd = {m.name: m.frame_id for m in db.messages if m.is_fd}
    assert classic == {msg.name: frame_id(1, msg) for msg in Msg}
    assert fd == {FD_MESSAGES[msg][0]: frame_id(1, msg, fd=True) for msg in FD_MESSAGES} == {"SENSORS_FD": 0x025,
                                                                                               "VOLTAGE_FD": 0x024}
    assert all(not m.is_extended_frame for m in db.messages)
    assert all(m.length <= 8 for m in db.messages if not m.is_fd)


@pytest.mark.parametrize("msg", list(Msg))
def test_e2e_header_layout(msg):
    message = load_database().get_message_by_name(msg.name)
    crc = message.get_signal_by_name("crc")
    counter = message.get_signal_by_name(Codec().counter_signal(msg))
    # the safety-relevant frames carry a CRC-16 (issue #20), the full status pages and heartbeats a CRC-8
    width = 16 if msg in (Msg.SENSORS, Msg.VOLTAGE, Msg.DC_LINK, Msg.HOST_COMMAND) else 8
    assert (crc.start, crc.length, counter.start, counter.length) == (0, width, width, 4)
    assert Codec().crc_bits[msg] == width


def test_every_dbc_range_is_representable():
    # the codec checks values against [minimum, maximum]; cantools then encodes without its own check
    for message in load_database().messages:
        for s in message.signals:
            raw_lo, raw_hi = (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)
            assert raw_lo <= round((s.minimum - s.offset) / s.scale) <= round((s.maximum - s.offset) / s.scale) <= raw_hi, s.name


def test_frame_id_layout():
    assert frame_id(0, Msg.HOST_COMMAND) == 0x001
    assert frame_id(1, Msg.SENSORS) == 0x023
    assert frame_id(NODE_ID_MAX, Msg.HEARTBEAT_CTRL) == 0x7FF
    with pytest.raises(NodeIdError, match="node_id"):
        frame_id(NODE_ID_MAX + 1, Msg.SENSORS)


def _choices(msg: Msg, signal: str) -> dict[int, str]:
    choices = load_database().get_message_by_name(msg.name).get_signal_by_name(signal).choices
    return {int(value): str(name) for value, name in choices.items()}


@pytest.mark.parametrize("msg", [Msg.PLANT_STATUS, Msg.CTRL_STATUS, Msg.HEARTBEAT_PLANT, Msg.HEARTBEAT_CTRL])
def test_state_enum_matches_dbc(msg):
    assert _choices(msg, "state") == {s.value: s.name for s in NodeState}


def test_command_and_controller_enums_match_dbc():
    assert _choices(Msg.HOST_COMMAND, "command") == {c.value: c.name for c in Command}
    for msg in (Msg.HOST_COMMAND, Msg.CTRL_STATUS):
        assert _choices(msg, "controller") == {c.value: c.name for c in ControllerKind}


def test_fault_bits_documented_in_dbc():
    db = load_database()
    listed = ", ".join(f"{flag.bit_length() - 1} {flag.name}" for flag in Fault)
    for msg in (Msg.PLANT_STATUS, Msg.CTRL_STATUS, Msg.HEARTBEAT_PLANT, Msg.HEARTBEAT_CTRL):
        assert listed in db.get_message_by_name(msg.name).get_signal_by_name("faults").comment


def test_bad_dbc_path_is_a_bench_error(tmp_path):
    with pytest.raises(DbcError, match="cannot load the protocol DBC"):
        load_database(str(tmp_path / "missing.dbc"))


def test_dbc_missing_a_message_is_named(tmp_path):
    text = DBC_PATH.read_text()
    trimmed = re.sub(r"BO_ 63 HEARTBEAT_CTRL:.*?\n\n", "", text, flags=re.S)
    trimmed = "\n".join(line for line in trimmed.splitlines() if " 63 " not in line)
    path = tmp_path / "trimmed.dbc"
    path.write_text(trimmed)
    with pytest.raises(DbcError, match="HEARTBEAT_CTRL is missing"):
        load_database(str(path))
