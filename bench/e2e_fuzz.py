"""How many foreign VOLTAGE frames the plant would apply: the residual acceptance rates of docs/protocol.md.

Usage: ``python bench/e2e_fuzz.py [--frames N] [--seed S]``  (default 10^6 frames per kind).
Prints a JSON object with, per kind ("random": random 6-byte payloads; "replayed": genuine answers of
another run, other challenges), the frames tried, how many the plant would take as VOLTAGE k of the
period it waits for (each judged against the same state: Receiver DLC, CRC with the challenge, counter
window, then the node's seq_echo and reach gate), the rate and the rate the design predicts; and a node
flood: the same random frames into a RUNNING plant node, how many were applied and after how many
frames Fault.E2E latched.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import uuid
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import can  # noqa: E402
import numpy as np  # noqa: E402

from drivers.bus import open_bus  # noqa: E402
from drivers.protocol import Codec, Msg, NodeState  # noqa: E402
from hil.config.plant import plant_config_from_dict  # noqa: E402
from plant_emulator.node import CONSUMES, NodeCfg, PlantNode  # noqa: E402


def waiting_plant(bus) -> PlantNode:
    """A lockstep plant that took VOLTAGE 0 and now waits for VOLTAGE 1 (counter 1 next)."""
    node = PlantNode(bus, plant_config_from_dict({}), NodeCfg())
    node.begin_lockstep()
    ctrl = Codec(1)
    node.start(0.0)
    node.handle(can.Message(arbitration_id=ctrl.ids[Msg.VOLTAGE], is_extended_id=False,
                            data=ctrl.encode_voltage(0, 40.0, 0.0, node.codec.voltage_challenges[0])))
    node.update()
    node.start(1e-3)
    assert node.state is NodeState.RUNNING
    return node


def accepted(node: PlantNode, frames) -> int:
    receiver = node.endpoint.receiver
    tracker = receiver.trackers[Msg.VOLTAGE]
    last = tracker.last
    vid = node.codec.ids[Msg.VOLTAGE]
    n = 0
    for data in frames:
        got = receiver.receive(vid, data)
        if got is not None and node.implausible(got[1]) is None:
            n += 1
        tracker.last = last
        tracker._run = 0
    return n


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    channel = f"e2e-fuzz-{uuid.uuid4().hex}"
    bus = open_bus(f"virtual:{channel}", receive_ids=[Codec(1).ids[m] for m in CONSUMES])
    rng = np.random.default_rng(args.seed)
    n = args.frames
    out = {"frames_per_kind": n}
    node = waiting_plant(bus)
    lo, hi = node.codec.signal_range(Msg.VOLTAGE, "u_alpha")
    reach = math.pi * node._u_reach ** 2 / (hi - lo) ** 2
    payloads = rng.integers(0, 256, (n, 6), dtype=np.uint8)
    got = accepted(node, (row.tobytes() for row in payloads))
    out["random"] = {"accepted": got, "rate": got / n, "predicted_rate": 2.0 ** -14 * reach}
    old = Codec(1)
    challenges = rng.integers(0, 256, n)
    u = rng.uniform(-200.0, 200.0, (n, 2))
    log = [old.encode_voltage(k % 16, u[k, 0], u[k, 1], int(challenges[k])) for k in range(n)]
    got = accepted(waiting_plant(bus), log)
    out["replayed"] = {"accepted": got, "rate": got / n, "predicted_rate": 2.0 ** -12}
    node = waiting_plant(bus)
    vid = node.codec.ids[Msg.VOLTAGE]
    applied, tripped_after = 0, None
    for i, row in enumerate(payloads):
        node.handle(can.Message(arbitration_id=vid, data=row.tobytes(), is_extended_id=False))
        if tripped_after is None and node.state is NodeState.FAULT:
            tripped_after = i + 1
        if node._u_new not in ((40.0, 0.0), (0.0, 0.0)):
            applied += 1
    out["node_flood"] = {"applied": applied, "e2e_tripped_after_frames": tripped_after, "state": node.state.name}
    bus.shutdown()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
