"""CAN logs over a real SocketCAN vcan0: the bench's log writer in every format fed by a socketcan bus (kernel
timestamps, the interface's own channel name) read back and decoded; and `up --bus socketcan:vcan0 --can-log`
with the plant emulator as a separate process, its log replayed bit for bit against the controller and the plant,
the run exported with the plant's own recording.

The formats are written in this process (what vcan adds is the socketcan frames, not a second bench run per
format; `up` writing every format is tested on the host, tests/hil/commands/test_can_log.py, .mf4 included);
`replay` and `export` run in this process too (`hil.commands.main.main`), on the session's one `up` over vcan0
(tests/vcan/conftest.py), so the micro-VM, where every Python start costs 10–60 s, starts no process for it."""

from __future__ import annotations

from pathlib import Path

import can
import cantools
import numpy as np
import pyarrow.parquet as pq
import pytest

from drivers.bus import open_bus
from drivers.canlog import FrameLog, LoggedBus, log_channel, read_channel
from drivers.protocol import DBC_PATH, Codec, Msg, NodeState
from tests.support.cli import run_json

ROOT = Path(__file__).resolve().parents[2]
#: the text and binary formats of python-can the bench writes without an extra package
FORMATS = [".blf", ".asc", ".log", ".csv", ".trc"]
FRAMES_EACH_WAY = 50

#: vcan tests are marked one way: through the vcan_channel fixture (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("vcan_channel")


@pytest.mark.parametrize("suffix", FORMATS)
def test_every_format_holds_every_socketcan_frame_both_ways(tmp_path, suffix):
    """A peer on vcan0 sends HEARTBEAT_PLANT k, the logged bus answers VOLTAGE k: the log holds all of them,
    in order, each decoding with the DBC, received ones as rx (CSV has no direction column), under vcan0."""
    codec, db = Codec(1), cantools.database.load_file(str(DBC_PATH))
    path = tmp_path / f"bus{suffix}"
    heartbeat_id, voltage_id = codec.ids[Msg.HEARTBEAT_PLANT], codec.ids[Msg.VOLTAGE]
    sent: list[tuple[int, bytes]] = []
    with can.Bus(interface="socketcan", channel="vcan0") as peer:
        raw = open_bus("socketcan:vcan0", receive_ids=[heartbeat_id])
        with LoggedBus(raw, FrameLog(path, log_channel("socketcan", "vcan0"))) as logged:
            for k in range(FRAMES_EACH_WAY):
                beat = codec.encode(Msg.HEARTBEAT_PLANT, {"state": int(NodeState.RUNNING), "faults": 0, "command_counter": 0})
                peer.send(can.Message(arbitration_id=heartbeat_id, data=beat, is_extended_id=False))
                got = logged.recv(10.0)
                assert got is not None and got.arbitration_id == heartbeat_id and bytes(got.data) == beat
                answer = codec.encode_voltage(k, 0.5 * k, -0.25 * k)
                logged.send(can.Message(arbitration_id=voltage_id, data=answer, is_extended_id=False))
                sent += [(heartbeat_id, beat), (voltage_id, answer)]
            stats = logged.log.stats()
    frames = list(can.LogReader(path))
    assert [(m.arbitration_id, bytes(m.data)) for m in frames] == sent
    for msg in frames:
        db.decode_message(msg.arbitration_id, msg.data)
    if suffix != ".csv":
        assert [m.is_rx for m in frames] == [m.arbitration_id == heartbeat_id for m in frames]
    assert stats["frames_dropped"] == 0 and stats["write_error"] == "" and stats["channel"] == "vcan0"
    # vcan0 is channel 0 (Vector's CAN 1) in every format that has a channel, as read_channel maps the reader's
    assert stats["channel_number"] == 0
    assert {read_channel(suffix, msg.channel) for msg in frames} == ({None} if suffix == ".csv" else {0})


def test_the_vcan_log_replays_bit_for_bit_and_the_run_exports_with_the_plants_truth(speed_step_over_vcan, capsys,
                                                                                    monkeypatch):
    monkeypatch.chdir(ROOT)
    out, report = speed_step_over_vcan.out, speed_step_over_vcan.report
    assert speed_step_over_vcan.code in (0, 1), speed_step_over_vcan.err
    assert report["embedded"] is False and report["faults"] == [] and report["can_log"]["frames_dropped"] == 0
    for plant in ((), ("--plant",)):
        code, summary, err = run_json(capsys, "replay", str(out / "bus.blf"), *plant)
        assert code == 0, err
        assert summary["agree"] and summary["bit_exact"] and summary["rows"] == report["ticks"]
    code, exported, err = run_json(capsys, "export", str(out))
    assert code == 0, err
    assert exported["sources"] == [str(out / "recording.rrd"), str(out / "plant.rrd")]
    table = pq.read_table(out / "recording.parquet")
    error = table["omega_m_ref"].to_numpy() - table["omega_m_meas"].to_numpy()  # the controller view reads the measurement (#17)
    assert np.sqrt(np.nanmean(error ** 2)) == pytest.approx(report["rmse_speed"], rel=1e-9)
    assert np.isfinite(table["omega_m_true"].to_numpy()).sum() >= report["ticks"]
