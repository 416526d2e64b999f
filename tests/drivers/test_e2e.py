"""E2E protection: CRC-16/CCITT-FALSE and CRC-8 SAE J1850 over the data ID, and the rolling-counter tracker."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drivers.e2e import CounterTracker, crc8_j1850, crc16_ccitt, crc_of, data_id_crc, e2e_crc, protect


def crc8_bitwise(data: bytes, crc: int) -> int:
    """Reference: shift register, poly 0x1D, MSB first."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


def test_sae_j1850_check_value():
    # SAE J1850 CRC-8 (start 0xFF, final XOR 0xFF) of "123456789" is 0x4B (AUTOSAR SWS CRC check value).
    assert crc8_j1850(b"123456789", 0xFF) ^ 0xFF == 0x4B


@given(st.binary(max_size=16), st.integers(0, 255))
def test_table_matches_bitwise_reference(data, start):
    assert crc8_j1850(data, start) == crc8_bitwise(data, start)


@given(st.integers(0, 0xFFFF), st.binary(min_size=1, max_size=8))
def test_e2e_crc_covers_data_id_then_payload(data_id, frame):
    expected = crc8_bitwise(bytes((data_id & 0xFF, data_id >> 8)) + frame[1:], 0x00)
    assert e2e_crc(data_id, frame) == expected
    assert protect(data_id, frame)[0] == expected
    assert protect(data_id, frame)[1:] == frame[1:]


@given(st.integers(0, 0x7FF), st.binary(min_size=2, max_size=8), st.data())
def test_every_single_bit_error_is_detected(data_id, frame, data):
    protected = bytearray(protect(data_id, frame))
    bit = data.draw(st.integers(0, 8 * len(protected) - 1))
    protected[bit // 8] ^= 1 << (bit % 8)
    assert protected[0] != e2e_crc(data_id, protected)


def crc16_bitwise(data: bytes, crc: int) -> int:
    """Reference: shift register, poly 0x1021, MSB first."""
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def test_crc16_ccitt_false_check_value():
    # CRC-16/CCITT-FALSE (AUTOSAR Crc_CalculateCRC16, E2E profile 5) of "123456789" is 0x29B1
    assert crc16_ccitt(b"123456789") == 0x29B1


@given(st.binary(max_size=16), st.integers(0, 0xFFFF))
def test_crc16_table_matches_bitwise_reference(data, start):
    assert crc16_ccitt(data, start) == crc16_bitwise(data, start)


@given(st.integers(0, 0xFFFF), st.integers(0, 0xFFFF), st.binary(min_size=2, max_size=8))
def test_e2e_crc16_covers_data_id_challenge_then_payload(data_id, challenge, frame):
    covered = bytes((data_id & 0xFF, data_id >> 8, challenge & 0xFF, challenge >> 8)) + frame[2:]
    expected = crc16_bitwise(covered, 0xFFFF)
    assert e2e_crc(data_id, frame, challenge, width=16, challenge_width=16) == expected
    protected = protect(data_id, frame, challenge, width=16, challenge_width=16)
    assert crc_of(protected, 16) == expected and protected[:2] == expected.to_bytes(2, "little")
    assert protected[2:] == frame[2:]


@given(st.integers(0, 0x7FF), st.binary(min_size=3, max_size=8), st.data())
def test_crc16_detects_every_error_of_up_to_3_bits_and_every_burst_up_to_16(data_id, frame, data):
    # CRC-16/CCITT has Hamming distance 4 up to 32 751 bits: every 1..3-bit error in a CAN frame is caught,
    # and so is every burst no longer than the CRC (docs/protocol.md's residual rates count the rest)
    protected = bytearray(protect(data_id, frame, width=16))
    n_bits = 8 * len(protected)
    bits = data.draw(st.sets(st.integers(0, n_bits - 1), min_size=1, max_size=3))
    if data.draw(st.booleans()):
        start = data.draw(st.integers(0, n_bits - 2))
        length = data.draw(st.integers(2, min(16, n_bits - start)))
        pattern = data.draw(st.integers(0, (1 << (length - 2)) - 1))
        bits = {start, start + length - 1} | {start + 1 + i for i in range(length - 2) if pattern >> i & 1}
    for bit in bits:
        protected[bit // 8] ^= 1 << (bit % 8)
    assert crc_of(protected, 16) != e2e_crc(data_id, protected, width=16)


def test_a_frame_of_another_data_id_fails_whatever_its_payload():
    # the ID goes into the register first: two IDs give registers that differ, and the payload cannot undo it
    frame = bytes(range(8))
    crcs = {e2e_crc(fid, frame, width=16) for fid in range(0x800)}
    assert len(crcs) == 0x800


def test_crc_width_must_be_8_or_16():
    with pytest.raises(ValueError, match="8, 16"):
        protect(0x22, bytes(8), width=12)


def test_data_id_out_of_range_rejected():
    with pytest.raises(ValueError, match="16 bits"):
        data_id_crc(0x10000)


def test_counter_tracker_verdicts():
    tracker = CounterTracker(max_delta=4)
    verdicts = [tracker.check(c) for c in (5, 6, 6, 9, 10, 2, 11, 15, 0)]
    # 10 -> 2 is delta 8 > 4: stale, and 11 still counts from 10 (a rejected frame never moves the window);
    # 11 -> 15 is delta 4: 3 lost; 15 -> 0 ok.
    assert verdicts == ["ok", "ok", "repeated", "lost:2", "ok", "stale", "ok", "lost:3", "ok"]
    assert (tracker.ok, tracker.repeated, tracker.stale, tracker.lost, tracker.resyncs) == (7, 1, 1, 5, 0)


def test_a_copy_after_a_stale_frame_is_still_a_repeat():
    # Issue #20: the window used to take every counter as its new reference, so after one rejected stale
    # frame an exact copy of the frame accepted last came out "ok" (and moved the controller's clock).
    tracker = CounterTracker(max_delta=4)
    assert [tracker.check(c) for c in (5, 6, 1, 6, 6, 14, 6)] == ["ok", "ok", "stale", "repeated", "repeated",
                                                                  "stale", "repeated"]
    assert tracker.ok == 2 and tracker.last == 6


def test_a_restarted_sender_is_taken_back_after_a_run_of_in_sequence_frames():
    tracker = CounterTracker(max_delta=4, resync_frames=3)
    assert [tracker.check(c) for c in (5, 6, 12, 13, 14, 15)] == ["ok", "ok", "stale", "stale", "resync", "ok"]
    assert tracker.resyncs == 1


@given(st.lists(st.integers(0, 15), min_size=1, max_size=40), st.integers(1, 15))
@settings(deadline=None)
def test_copies_of_frames_never_resynchronise_the_window(history, copies):
    # Whatever frames came before, replaying copies of one frame is accepted at most once, and copies never
    # form a resync run of their own: the first copy may complete a run of resync_frames - 1 in-sequence
    # frames the history ended with (history [.., 9, 10], then a copy of an earlier 11: a restarted sender
    # looks the same; docs/protocol.md states that residual), no later copy resyncs.
    tracker = CounterTracker(max_delta=4)
    for c in history:
        tracker.check(c)
    copy = history[len(history) // 2]
    accepted = [tracker.check(copy) for _ in range(copies)]
    assert sum(v == "ok" or v.startswith("lost") for v in accepted) <= 1
    assert "resync" not in accepted[1:]
    if accepted[0] == "resync":
        tail = history[-(tracker.resync_frames - 1):]
        assert [(c - copy) % 16 for c in tail] == list(range(16 - len(tail), 16))  # they ran on by 1 up to it


def test_copies_alone_never_resynchronise_a_window():
    tracker = CounterTracker(max_delta=4)
    for c in (0, 1, 2):
        tracker.check(c)
    assert [tracker.check(11) for _ in range(20)] == ["stale"] * 20 and tracker.last == 2


def test_a_tracker_that_expects_a_counter_accepts_only_that_one_first():
    tracker = CounterTracker(max_delta=3, expect=0)
    assert [tracker.check(c) for c in (15, 0, 0, 1)] == ["repeated", "ok", "repeated", "ok"]
    assert tracker.expected() == 2


@pytest.mark.parametrize("bad", [0, 16])
def test_counter_tracker_rejects_bad_window(bad):
    with pytest.raises(ValueError, match="max_delta"):
        CounterTracker(max_delta=bad)
