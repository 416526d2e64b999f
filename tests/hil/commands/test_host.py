"""Host commands judge what they heard: nothing (NO_ANSWER), a controller in FAULT that refused the command
(FAULT, naming the fault bits and the plant's state), or a controller that stayed in another state."""

import argparse

from drivers.protocol import Fault, NodeState
from hil.commands.host import _unconfirmed
from hil.commands.status import FAULT, NO_ANSWER

ARGS = argparse.Namespace(timeout=2.0, bus="socketcan:vcan0", node_id=1)


def _frame(state: NodeState, faults: Fault = Fault(0)) -> dict:
    return {"state": int(state), "faults": int(faults)}


def test_nothing_heard_is_no_answer_and_asks_whether_a_bench_runs(capsys):
    assert _unconfirmed(ARGS, {}) == NO_ANSWER
    assert "is a bench running on socketcan:vcan0 with node id 1?" in capsys.readouterr().err


def test_a_controller_in_fault_refused_the_command_and_the_plant_is_named(capsys):
    status = {"controller_latest": _frame(NodeState.FAULT, Fault.PEER),
              "plant_latest": _frame(NodeState.FAULT, Fault.OVERSPEED)}
    assert _unconfirmed(ARGS, status) == FAULT
    err = capsys.readouterr().err
    assert "the controller is in FAULT (faults PEER)" in err
    assert "plant state FAULT, faults OVERSPEED" in err and "pmsm-bench clear" in err


def test_a_controller_that_stayed_in_another_state_did_not_take_the_command(capsys):
    assert _unconfirmed(ARGS, {"controller_latest": _frame(NodeState.DISABLED)}) == NO_ANSWER
    err = capsys.readouterr().err
    assert "stayed in DISABLED for 2.0 s" in err and "plant: nothing heard" in err
