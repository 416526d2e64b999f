"""10^5 random frames into each node's Receiver: nothing raises, every frame is counted by kind; 10^6 random
SENSORS frames pass the CRC-16 at 2^-16 (docs/protocol.md, residual rates)."""

import random

import pytest

from drivers.e2e import protect
from drivers.protocol import ERROR_KINDS, Codec, Msg, Receiver

N_FRAMES = 100_000

NODE_CONSUMES = {
    "plant": (Msg.VOLTAGE, Msg.HOST_COMMAND, Msg.HEARTBEAT_CTRL),
    "controller": (Msg.SENSORS, Msg.HOST_COMMAND, Msg.HEARTBEAT_PLANT, Msg.PLANT_STATUS),
    "host": (Msg.PLANT_STATUS, Msg.CTRL_STATUS, Msg.HEARTBEAT_PLANT, Msg.HEARTBEAT_CTRL),
}


def random_frames(codec: Codec, rng: random.Random, n: int):
    """Random 11-bit IDs (a third uniform, the rest this bench's), DLC 0..8, random payloads;
    half of the frames with a bench ID get a valid CRC so that they reach the decoders."""
    bench_ids = list(codec.ids.values())
    for _ in range(n):
        fid = rng.randrange(0x800) if rng.random() < 1 / 3 else rng.choice(bench_ids)
        data = rng.randbytes(rng.randrange(9))
        msg = codec.msg_of_id(fid)
        if msg is not None and len(data) >= codec.crc_bits[msg] // 8 and rng.random() < 0.5:
            data = protect(fid, data, width=codec.crc_bits[msg])
        yield fid, data


@pytest.mark.parametrize("node", sorted(NODE_CONSUMES))
def test_random_frames_are_all_counted(node):
    codec = Codec(node_id=1)
    receiver = Receiver(codec, NODE_CONSUMES[node])
    rng = random.Random(node)
    accepted = sum(receiver.receive(fid, data) is not None for fid, data in random_frames(codec, rng, N_FRAMES))
    counts = receiver.counters
    assert counts.received == N_FRAMES
    assert counts.ok == accepted
    assert counts.rejected == sum(getattr(counts, kind) for kind in ERROR_KINDS) == N_FRAMES - accepted
    # the kinds random frames can produce all occurred (nan is encode-side, seq is counted by nodes)
    for kind in ("dlc", "crc", "unknown_id", "counter"):
        assert getattr(counts, kind) > 0, kind
    assert counts.ok > 0
    if node != "plant":
        assert counts.decode > 0  # PLANT_STATUS pages 4..15
    assert counts.range > 0  # enums outside their VAL_ tables
    assert set(counts.as_dict()) == {"ok", "lost", *ERROR_KINDS}


N_CRC_FUZZ = 1_000_000


def test_random_sensors_frames_pass_the_crc16_at_its_rate():
    # what a controller's Receiver takes of random SENSORS frames (HOST_COMMAND shares the CRC code, checked
    # in tests/drivers/test_e2e.py; the VOLTAGE rates at 10^6 are tests/plant_emulator/test_node_e2e.py's)
    import numpy as np

    msg = Msg.SENSORS
    codec = Codec(node_id=1)
    receiver = Receiver(codec, (msg,))
    fid, length = codec.ids[msg], codec.message(msg).length
    rows = np.random.default_rng(int(msg)).integers(0, 256, (N_CRC_FUZZ, length), dtype=np.uint8)
    tracker = receiver.trackers[msg]
    accepted = 0
    for row in rows:
        accepted += receiver.receive(fid, row.tobytes()) is not None
        tracker.last = 0  # each frame judged against the same window
    counts = receiver.counters
    passed = N_CRC_FUZZ - counts.crc
    # 2^-16 of 10^6 is 15.3 (Poisson: outside 5..30 with P < 1e-3); with the CRC-8 it was 3 906; the
    # counter window (4 of 16 after counter 0) takes about a quarter of those
    assert 5 <= passed <= 30, counts.as_dict()
    assert counts.dlc == 0 and accepted == counts.ok <= passed
