"""Host commands for a running bench: `set speed`, `enable`, `disable`, `clear`, `status`.

Each opens the bus (--bus, else python-can's configuration, else vcan0; the embedded fallback's virtual bus lives inside the
`up` process and cannot be reached from another one), reads the controller's heartbeat for the HOST_COMMAND
counter it accepts next, sends one HOST_COMMAND with it and then reads the
controller's CTRL_STATUS until the command shows, then the plant's state for PLANT_SETTLE_S: a plant that
reports a fault then (a trip the command caused) exits 3, FAULT. A command that does not show within
`--timeout` exits 3 (FAULT) when the controller was heard in FAULT (it refuses ENABLE until CLEAR_FAULT),
else 4 (NO_ANSWER).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

from hil.commands import options
from hil.commands import status as status_codes
from hil.commands.status import NO_ANSWER
from hil.errors import BenchError


def _common(p: argparse.ArgumentParser) -> None:
    options.add_bus(p)
    options.add_node_id(p)
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for the controller's answer")


def add_set_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("what", choices=("speed",), help="what to set")
    p.add_argument("value", type=float, help="speed set-point [rad/s] (mechanical)")
    _common(p)


def add_enable_arguments(p: argparse.ArgumentParser) -> None:
    _common(p)


add_disable_arguments = add_clear_arguments = add_enable_arguments


def add_status_arguments(p: argparse.ArgumentParser) -> None:
    _common(p)
    options.add_json(p, "the status")


#: where collect() keeps the newest state-carrying frame of each node
LATEST = {}


class Host:
    """A short-lived HOST node on the bench's bus."""

    def __init__(self, args: argparse.Namespace) -> None:
        from drivers.bus import open_bus
        from drivers.protocol import Codec, Msg

        from hil.session.bench import choose_bus

        args.bus = choose_bus(args.bus, embedded_fallback=False)[0]
        if args.bus.split(":", 1)[0] == "virtual":
            raise BenchError(f"--bus {args.bus}: a virtual bus only exists inside its own process; "
                             "run the bench on vcan0 or a real adapter to steer it from here")
        self.codec = Codec(args.node_id)
        self.msg = Msg
        LATEST.update({Msg.CTRL_STATUS: "controller_latest", Msg.HEARTBEAT_CTRL: "controller_latest",
                       Msg.PLANT_STATUS: "plant_latest", Msg.HEARTBEAT_PLANT: "plant_latest"})
        self.timeout_s = args.timeout
        listen = (Msg.CTRL_STATUS, Msg.HEARTBEAT_CTRL, Msg.PLANT_STATUS, Msg.HEARTBEAT_PLANT)
        self.bus = open_bus(args.bus, receive_ids=[self.codec.ids[m] for m in listen], options=options.bus_options(args))

    def send(self, command, **signals) -> None:
        import can

        values = {"command": int(command), "controller": 0, "omega_m_ref": 0.0, **signals}
        self.codec.set_tx_counter(self.msg.HOST_COMMAND, self.command_counter())
        data = self.codec.encode(self.msg.HOST_COMMAND, values)
        self.bus.send(can.Message(arbitration_id=self.codec.ids[self.msg.HOST_COMMAND], data=data,
                                  is_extended_id=False))

    def command_counter(self) -> int:
        """The HOST_COMMAND counter the controller accepts next, from its heartbeat (10 Hz; 0 when none is
        heard within --timeout: a fresh controller expects 0). Replaying a command already carried out
        therefore fails its counter check (docs/protocol.md)."""
        heard = self.collect(lambda status: "heartbeat_ctrl" in status)
        heartbeat = heard.get("heartbeat_ctrl")
        return 0 if heartbeat is None else int(heartbeat["command_counter"])

    def collect(self, until=lambda status: False) -> dict:
        """Decoded status frames by kind/page until `until(status)` holds or the timeout passes."""
        status: dict = {}
        by_id = {self.codec.ids[m]: m for m in (self.msg.CTRL_STATUS, self.msg.HEARTBEAT_CTRL,
                                               self.msg.PLANT_STATUS, self.msg.HEARTBEAT_PLANT)}
        end = time.monotonic() + self.timeout_s
        while time.monotonic() < end:
            frame = self.bus.recv(max(0.0, min(0.05, end - time.monotonic())))
            if frame is None or frame.arbitration_id not in by_id:
                continue
            kind = by_id[frame.arbitration_id]
            try:
                values = self.codec.decode(kind, frame.data)
            except Exception:
                continue
            key = kind.name.lower() + (f"_page{int(values['page'])}" if "page" in values else "")
            status[key] = values
            if "page" not in values or int(values["page"]) == 0:  # state and faults: the newest frame wins
                status[LATEST[kind]] = values
            if until(status):
                break
        return status

    def close(self) -> None:
        self.bus.shutdown()


#: after the controller confirmed a command, the plant's state is read for this long, so a trip the
#: command caused (e.g. an over-current right after a DISABLE) is reported, not missed
PLANT_SETTLE_S = 0.3


def _state_name(value) -> str:
    from drivers.protocol import NodeState

    return NodeState(int(value)).name


def _fault_names(value) -> str:
    from drivers.protocol import Fault

    names = [f.name for f in Fault if f & int(value)]
    return ", ".join(names) or "none"


def _shown(key: str, value):
    """A status signal as a user reads it: states, fault bits and the controller kind by name."""
    from drivers.protocol import ControllerKind

    if key == "state":
        return _state_name(value)
    if key == "faults":
        return _fault_names(value)
    if key == "controller":
        return ControllerKind(int(value)).name.lower().replace("_", "-")
    return value


def _plant_state(status: dict) -> tuple[str, int] | None:
    """(state name, fault bits) of the newest of the plant's PLANT_STATUS page 0 and HEARTBEAT_PLANT frames."""
    latest = status.get("plant_latest")
    return None if latest is None else (_state_name(latest["state"]), int(latest["faults"]))


def _command_and_confirm(args, command, expect, **signals) -> int:
    host = Host(args)
    try:
        host.send(command, **signals)
        status = host.collect(lambda s: expect(s))
        if expect(status):
            # the plant's state after the command: at least PLANT_SETTLE_S (a trip it caused shows), and
            # until the plant has been heard (a slow host), at most --timeout
            for key in ("plant_status_page0", "heartbeat_plant", "plant_latest"):
                status.pop(key, None)
            host.timeout_s = PLANT_SETTLE_S
            status.update(host.collect(lambda s: False))
            if _plant_state(status) is None:
                host.timeout_s = args.timeout
                status.update(host.collect(lambda s: _plant_state(s) is not None))
    finally:
        host.close()
    if not expect(status):
        return _unconfirmed(args, status)
    latest = status.get("controller_latest")
    line = f"controller state {_state_name(latest['state'])}" if latest else "controller answered"
    plant = _plant_state(status)
    if plant is None:
        print(f"{line}; plant: nothing heard within {PLANT_SETTLE_S + args.timeout:g} s")
        return 0
    print(f"{line}; plant state {plant[0]}, faults {_fault_names(plant[1])}")
    return status_codes.FAULT if plant[1] else 0


def _unconfirmed(args, status: dict) -> int:
    """The command never showed within --timeout. A controller heard in FAULT refused it (FAULT, with the
    fault bits and the plant's state: clear first); one heard in another state did not take it, and one
    not heard at all may not be running (NO_ANSWER both)."""
    latest = status.get("controller_latest")
    if latest is None:
        print(f"pmsm-bench: no confirmation from the controller within {args.timeout} s "
              f"(is a bench running on {args.bus} with node id {args.node_id}?)", file=sys.stderr)
        return NO_ANSWER
    state = _state_name(latest["state"])
    plant = _plant_state(status)
    plant_text = "plant: nothing heard" if plant is None else f"plant state {plant[0]}, faults {_fault_names(plant[1])}"
    if state == "FAULT":
        print(f"pmsm-bench: the controller is in FAULT (faults {_fault_names(latest['faults'])}) and did not carry "
              f"the command out; {plant_text}. The run's report names the cause; `pmsm-bench clear` "
              "releases the latch", file=sys.stderr)
        return status_codes.FAULT
    print(f"pmsm-bench: the controller stayed in {state} for {args.timeout} s: the command did not take effect "
          f"({plant_text})", file=sys.stderr)
    return NO_ANSWER


def _ctrl_state(status: dict) -> int | None:
    """The controller's state in the newest of its CTRL_STATUS page 0 and HEARTBEAT_CTRL frames."""
    latest = status.get("controller_latest")
    return None if latest is None else int(latest["state"])


def run_set(args: argparse.Namespace) -> int:
    from drivers.protocol import Codec, Command, Msg

    low, high = Codec(args.node_id).signal_range(Msg.HOST_COMMAND, "omega_m_ref")
    if not low <= args.value <= high:
        raise BenchError(f"speed {args.value} rad/s is outside the wire range {low:g} … {high:g} rad/s")

    def confirmed(status) -> bool:
        page4 = status.get("ctrl_status_page4")
        return page4 is not None and abs(page4["omega_m_ref"] - args.value) <= 0.011

    return _command_and_confirm(args, Command.SET_SPEED, confirmed, omega_m_ref=args.value)


def _state_command(command_name: str, target: str):
    def run(args: argparse.Namespace) -> int:
        from drivers.protocol import Command, NodeState

        want = int(NodeState[target])
        return _command_and_confirm(args, Command[command_name], lambda s: _ctrl_state(s) == want)

    return run


run_enable = _state_command("ENABLE", "RUNNING")
run_disable = _state_command("DISABLE", "DISABLED")
run_clear = _state_command("CLEAR_FAULT", "DISABLED")


def run_status(args: argparse.Namespace) -> int:
    host = Host(args)
    try:
        status = host.collect(lambda s: {"ctrl_status_page0", "plant_status_page0", "ctrl_status_page4"} <= set(s))
    finally:
        host.close()
    if not status:
        print(f"pmsm-bench status: nothing heard on {args.bus} within {args.timeout} s "
              f"(is a bench running there with node id {args.node_id}?)", file=sys.stderr)
        return NO_ANSWER
    status = {k: v for k, v in status.items() if not k.endswith("_latest")}
    if args.json:
        print(json.dumps(status))
        return 0
    for key, values in sorted(status.items()):
        shown = {k: _shown(k, v) for k, v in values.items() if k not in ("counter", "page")}
        print(f"{key}: " + ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in shown.items()))
    return 0
