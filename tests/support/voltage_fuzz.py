"""What the plant would take of foreign VOLTAGE frames, each judged against one state: the residual
acceptance rates of docs/protocol.md (tests/plant_emulator/test_node_e2e.py and bench/e2e_fuzz.py)."""

from __future__ import annotations

from collections.abc import Iterable

from drivers.e2e import protect
from drivers.protocol import FrameError, Msg
from plant_emulator.node import PlantNode


def accepted_count(node: PlantNode, frames: Iterable[bytes]) -> int:
    """Frames the plant would take as VOLTAGE k of this period (Receiver: DLC, CRC with the challenge,
    counter window; node: seq_echo, reach), each judged against the same state (the window put back)."""
    receiver = node.endpoint.receiver
    tracker = receiver.trackers[Msg.VOLTAGE]
    last = tracker.last
    vid = node.codec.ids[Msg.VOLTAGE]
    receive, implausible = receiver.receive, node.implausible
    accepted = 0
    for data in frames:
        got = receive(vid, data)
        if got is not None and implausible(got[1]) is None:
            accepted += 1
        tracker.last = last
        tracker._run = 0
    return accepted


def crc_passes(node: PlantNode, frames: Iterable[bytes]) -> int:
    """Frames whose CRC the plant's codec accepts (with the challenge of their seq_echo)."""
    decode, passed = node.codec.decode_voltage, 0
    for data in frames:
        try:
            decode(data)
        except FrameError as exc:
            if exc.kind != "crc":
                raise
            continue
        passed += 1
    return passed


def with_valid_crc(node: PlantNode, frames: Iterable[bytes]) -> list[bytes]:
    """Each frame with the CRC the plant expects of its seq_echo (bits 20..23): what the CRC lets through."""
    vid, challenges = node.codec.ids[Msg.VOLTAGE], node.codec.voltage_challenges
    return [protect(vid, data, challenges[data[2] >> 4], width=16, challenge_width=16) for data in frames]
