"""How many foreign VOLTAGE frames the plant would apply: the residual acceptance rates of docs/protocol.md.

Usage: ``python bench/e2e_fuzz.py [--frames N] [--seed S]``  (default 10^6 frames per kind).
Prints a JSON object with, per kind ("random": random 8-byte payloads; "replayed": genuine answers of
another run, other challenges), the frames tried, how many the plant would take as VOLTAGE k of the
period it waits for (each judged against the same state: Receiver DLC, CRC with the challenge, counter
window, then the node's seq_echo and reach gate), and, since with the CRC-16 that is too rare to count
in 10^6, each factor on its own: how many pass the CRC, and of the same payloads given the CRC the
plant expects, how many pass the rest; their product is the rate, next to the rate the design
predicts. And a node flood: the same random frames into a RUNNING plant node, how many were applied and
after how many frames Fault.E2E latched.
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
from tests.support.voltage_fuzz import accepted_count, crc_passes, with_valid_crc  # noqa: E402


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


def factors(node: PlantNode, frames: list[bytes], predicted_rest: float) -> dict:
    n = len(frames)
    crc = crc_passes(node, frames)
    rest = accepted_count(node, with_valid_crc(node, frames))
    return {"accepted": accepted_count(node, frames), "crc_passed": crc, "crc_rate": crc / n,
            "rest_passed_given_crc": rest, "rest_rate": rest / n, "rate": crc * rest / n ** 2,
            "predicted_rate": 2.0 ** -16 * predicted_rest}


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
    dlc = node.codec.message(Msg.VOLTAGE).length
    payloads = rng.integers(0, 256, (n, dlc), dtype=np.uint8)
    out["random"] = factors(node, [row.tobytes() for row in payloads], 2.0 ** -6 * reach)
    old = Codec(1)
    challenges = rng.integers(0, 1 << 16, n)
    u = rng.uniform(-200.0, 200.0, (n, 2))
    log = [old.encode_voltage(k % 16, u[k, 0], u[k, 1], int(challenges[k])) for k in range(n)]
    out["replayed"] = factors(waiting_plant(bus), log, 2.0 ** -4)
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
