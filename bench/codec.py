"""Cost of encoding and decoding each bench message, in µs per call.

Usage: ``python bench/codec.py [--number N]``.
Prints a JSON object: ``encode_us`` and ``decode_us``, each keyed by message name (SENSORS and VOLTAGE
through the generated fast path, the others through cantools plus the E2E CRC/counter), and
``cantools_encode_us`` / ``cantools_decode_us`` for SENSORS and VOLTAGE (plain cantools
``Message.encode(strict=True)`` / ``decode``, no CRC) measured in the same run, so the speed-up is the
ratio. Each figure is the best of 5 repeats of N calls (default 20000): a shared machine only adds time.
"""

from __future__ import annotations

import argparse
import json
import sys
import timeit
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from drivers.protocol import Codec, Command, ControllerKind, FrameCounters, Msg, NodeState  # noqa: E402

REPEATS = 5


def _best_us(call, number: int) -> float:
    return round(min(timeit.repeat(call, number=number, repeat=REPEATS)) / number * 1e6, 3)


def _slow_signals() -> dict[Msg, dict]:
    rx = FrameCounters().status_signals()
    return {
        Msg.PLANT_STATUS: {"page": 0, "state": NodeState.RUNNING, "faults": 0, "u_dc": 540.0, "tau_load": 7.0},
        Msg.CTRL_STATUS: {"page": 1, **{k: rx[k] for k in ("rx_dlc", "rx_crc", "rx_counter")}},
        Msg.HOST_COMMAND: {"command": Command.SET_SPEED, "controller": ControllerKind.BACKSTEPPING, "omega_m_ref": 100.0},
        Msg.HEARTBEAT_PLANT: {"state": NodeState.RUNNING, "faults": 0, "command_counter": 0},
        Msg.HEARTBEAT_CTRL: {"state": NodeState.RUNNING, "faults": 0, "command_counter": 0},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--number", type=int, default=20000, help="calls per repeat")
    args = parser.parse_args()
    codec = Codec()
    n = args.number
    sensors = codec.encode_sensors(5, 1.23, -4.56, 3.0, 100.5)
    voltage = codec.encode_voltage(5, 100.0, -200.0)
    encode_us = {
        "SENSORS": _best_us(lambda: codec.encode_sensors(5, 1.23, -4.56, 3.0, 100.5), n),
        "VOLTAGE": _best_us(lambda: codec.encode_voltage(5, 100.0, -200.0), n),
    }
    decode_us = {
        "SENSORS": _best_us(lambda: codec.decode_sensors(sensors), n),
        "VOLTAGE": _best_us(lambda: codec.decode_voltage(voltage), n),
    }
    slow_n = max(1, n // 10)
    for msg, signals in _slow_signals().items():
        frame = codec.encode(msg, signals)
        encode_us[msg.name] = _best_us(lambda: codec.encode(msg, signals), slow_n)
        decode_us[msg.name] = _best_us(lambda: codec.decode(msg, frame), slow_n)
    reference = {
        Msg.SENSORS: ({"crc": 0, "seq": 5, "i_a": 1.23, "i_b": -4.56, "theta_e": 3.0, "omega_m": 100.5}, sensors),
        Msg.VOLTAGE: ({"crc": 0, "counter": 0, "seq_echo": 5, "u_alpha": 100.0, "u_beta": -200.0}, voltage),
    }
    cantools_encode_us, cantools_decode_us = {}, {}
    for msg, (signals, frame) in reference.items():
        message = codec.message(msg)
        cantools_encode_us[msg.name] = _best_us(lambda: message.encode(signals, strict=True), slow_n)
        cantools_decode_us[msg.name] = _best_us(lambda: message.decode(frame), slow_n)
    print(json.dumps({
        "encode_us": encode_us,
        "decode_us": decode_us,
        "cantools_encode_us": cantools_encode_us,
        "cantools_decode_us": cantools_decode_us,
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
