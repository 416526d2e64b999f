"""A stand-in for rerun.notebook.Viewer (the rerun-notebook widget is not a bench dependency): it takes what
RunFolder.show() gives a viewer, keeps the stream's data in memory, and counts `display()` calls."""

from __future__ import annotations

import rerun.notebook as rrn


class FakeViewer:
    shown: list[FakeViewer] = []

    def __init__(self, *, width=None, height=None, recording=None, blueprint=None) -> None:
        self.width, self.height, self.recording, self.blueprint = width, height, recording, blueprint
        self.memory = recording.memory_recording()  # the data a real viewer's callback sink would get
        self.displayed = 0

    def display(self) -> None:
        self.displayed += 1
        FakeViewer.shown.append(self)

    def data(self) -> bytes:
        """Everything sent to the viewer so far, as .rrd bytes."""
        self.recording.flush()
        return self.memory.drain_as_bytes()


def install(monkeypatch) -> type[FakeViewer]:
    """rerun.notebook as if rerun-notebook were installed, its Viewer the stand-in; returns the stand-in class."""
    FakeViewer.shown = []
    monkeypatch.setattr(rrn, "HAS_NOTEBOOK", True)
    monkeypatch.setattr(rrn, "Viewer", FakeViewer)
    return FakeViewer
