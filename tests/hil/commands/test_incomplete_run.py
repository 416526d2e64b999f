"""Issue #20: one forged frame claiming the plant STOPPED ended a run at 2 589 of 4 000 ticks as PASS, exit 0.
Now the run is INCOMPLETE (exit 1) and says why; the frame is injected by a third bus on the run's
in-process channel (drivers.local_bus, what `up --bus virtual:…` runs on), with the counter after the plant's own last heartbeat (so it passes every E2E check)."""

from __future__ import annotations

import json
import threading
import uuid

import can

from drivers.protocol import Codec, Msg, NodeState
from drivers.local_bus import LocalBus
from hil.commands import status
from hil.commands.main import main


def _forge_stopped_after(channel: str, sensors_frames: int, done: threading.Event) -> None:
    codec = Codec(1)
    with LocalBus(channel) as bus:  # the embedded bench's in-process bus (drivers.local_bus), a third node on it
        seen, last_heartbeat = 0, None
        while not done.is_set() and seen < sensors_frames:
            frame = bus.recv(0.5)
            if frame is None:
                continue
            if frame.arbitration_id == codec.ids[Msg.SENSORS]:
                seen += 1
            elif frame.arbitration_id == codec.ids[Msg.HEARTBEAT_PLANT]:
                last_heartbeat = frame
        while not done.is_set() and last_heartbeat is None:
            frame = bus.recv(0.5)
            if frame is not None and frame.arbitration_id == codec.ids[Msg.HEARTBEAT_PLANT]:
                last_heartbeat = frame
        if last_heartbeat is None:
            return
        codec.set_tx_counter(Msg.HEARTBEAT_PLANT, (last_heartbeat.data[1] + 1) % 16)
        data = codec.encode(Msg.HEARTBEAT_PLANT, {"state": int(NodeState.STOPPED), "faults": 0, "command_counter": 0})
        bus.send(can.Message(arbitration_id=codec.ids[Msg.HEARTBEAT_PLANT], data=data, is_extended_id=False))


def test_one_forged_stopped_frame_does_not_end_a_run_as_pass(tmp_path, capsys):
    channel = f"forged-{uuid.uuid4().hex}"
    done = threading.Event()
    injector = threading.Thread(target=_forge_stopped_after, args=(channel, 500, done))
    injector.start()
    try:
        code = main(["up", "scenarios/speed-step.toml", "--bus", f"virtual:{channel}", "--rerun", "off",
                     "--no-progress", "--json", "--out", str(tmp_path / "run"), "--duration", "3.0"])
    finally:
        done.set()
        injector.join(10.0)
    report = json.loads((tmp_path / "run" / "report.json").read_text())
    assert report["ticks"] < report["ticks_planned"] == 3000
    assert report["verdict"] == "INCOMPLETE" and code == status.FAILED
    assert report["incomplete"] == [f"ran {report['ticks']} of 3000 planned ticks"]
    assert "INCOMPLETE: ran" in capsys.readouterr().err
