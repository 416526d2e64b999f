"""The controller's own fault: a non-finite value inside a control step."""

from __future__ import annotations


class ControllerFault(RuntimeError):
    """A control step produced a non-finite value; `signal` names the first one found.

    The controller's state is then meaningless: the caller applies zero voltage,
    latches the fault and calls `reset()` before running again.
    """

    def __init__(self, signal: str, value: float) -> None:
        self.signal = signal
        self.value = value
        super().__init__(f"controller fault: {signal} = {value!r} is not finite (reset the controller)")
