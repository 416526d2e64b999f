"""The C example controller (examples/c-controller) for the host tests: built with the system compiler, loaded
with ctypes, and put on a python-can bus by a thread that only moves frames (the job main.c does on SocketCAN)."""

from __future__ import annotations

import ctypes
import subprocess
import threading
import time
from pathlib import Path

import can

ROOT = Path(__file__).resolve().parents[2]
SOURCE = ROOT / "examples" / "c-controller"


class Frame(ctypes.Structure):
    _fields_ = [("id", ctypes.c_uint32), ("len", ctypes.c_uint8), ("data", ctypes.c_uint8 * 8)]


class Machine(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double) for name in ("n_p", "R_s", "L_d", "L_q", "psi_f", "J", "B", "u_dc", "i_max")]


class Gains(ctypes.Structure):
    _fields_ = [(name, ctypes.c_double) for name in
                ("speed_bandwidth", "current_bandwidth", "prefilter_bandwidth", "delay_samples")]


def build(out_dir: Path) -> Path:
    """`make` of examples/c-controller into out_dir (-Wall -Wextra -Werror); the shared library's path."""
    proc = subprocess.run(["make", "-s", "-C", str(SOURCE), f"OUT={out_dir}"], capture_output=True, text=True)
    assert proc.returncode == 0, f"the C example does not build with the system compiler:\n{proc.stderr}"
    return out_dir / "libpmsm_ctrl.so"


class CNode:
    """One ctrl_node of the library: receive(frame) and poll(now) return the frames it sends."""

    def __init__(self, library: Path, node_id: int = 1, ts_s: float = 1e-3, machine: Machine | None = None) -> None:
        lib = ctypes.CDLL(str(library))
        lib.ctrl_node_size.restype = ctypes.c_size_t
        lib.ctrl_crc.restype = ctypes.c_uint8
        lib.ctrl_law_step.argtypes = [ctypes.c_void_p] + [ctypes.c_double] * 5 + [ctypes.POINTER(ctypes.c_double)] * 2
        lib.ctrl_init.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(Machine), ctypes.POINTER(Gains),
                                  ctypes.c_double]
        lib.ctrl_poll.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.POINTER(Frame), ctypes.c_int]
        lib.ctrl_receive.argtypes = [ctypes.c_void_p, ctypes.POINTER(Frame), ctypes.POINTER(Frame), ctypes.c_int]
        self.lib = lib
        self.node = ctypes.create_string_buffer(lib.ctrl_node_size())
        if machine is None:
            machine = Machine()
            lib.ctrl_default_machine(ctypes.byref(machine))
        gains = Gains()
        lib.ctrl_default_gains(ctypes.byref(gains))
        lib.ctrl_init(self.node, node_id, ctypes.byref(machine), ctypes.byref(gains), ts_s)
        self._out = (Frame * 2)()
        self._u = (ctypes.c_double(), ctypes.c_double())

    def _frames(self, n: int) -> list[can.Message]:
        return [can.Message(arbitration_id=f.id, data=bytes(f.data[:f.len]), is_extended_id=False)
                for f in self._out[:n]]

    def receive(self, msg: can.Message) -> list[can.Message]:
        frame = Frame(msg.arbitration_id, len(msg.data), (ctypes.c_uint8 * 8)(*msg.data))
        return self._frames(self.lib.ctrl_receive(self.node, ctypes.byref(frame), self._out, 2))

    def poll(self, now_s: float) -> list[can.Message]:
        return self._frames(self.lib.ctrl_poll(self.node, now_s, self._out, 2))

    def law_step(self, i_a: float, i_b: float, theta_e: float, omega_m: float, omega_sp: float) -> tuple[float, float]:
        u_a, u_b = self._u
        if self.lib.ctrl_law_step(self.node, i_a, i_b, theta_e, omega_m, omega_sp, ctypes.byref(u_a), ctypes.byref(u_b)):
            raise ArithmeticError("the C law returned a non-finite voltage")
        return u_a.value, u_b.value


class CControllerOnBus:
    """A CNode answering on python-can bus `channel` (virtual) from its own thread, until the context ends."""

    def __init__(self, library: Path, channel: str) -> None:
        self.node = CNode(library)
        self.bus = can.Bus(interface="virtual", channel=channel)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        bus, node = self.bus, self.node
        while not self._stop.is_set():
            msg = bus.recv(0.002)
            out = node.receive(msg) if msg is not None else []
            for frame in out + node.poll(time.monotonic()):
                bus.send(frame)

    def __enter__(self) -> CControllerOnBus:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self.thread.join(10.0)
        self.bus.shutdown()
