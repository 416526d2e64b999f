"""The shared progress line: nothing for a run shorter than FIRST_LINE_AFTER_S, then the caller's text
once every UPDATE_PERIOD_S on stderr (one line each when stderr is not a terminal)."""

import time

from hil.session import progress
from hil.session.progress import Progress


def test_a_short_run_prints_nothing(capsys):
    with Progress(lambda: "never", True) as shown:
        time.sleep(0.05)
    assert shown.printed == 0 and capsys.readouterr().err == ""


def test_a_long_run_prints_the_callers_text_once_a_period(capsys, monkeypatch):
    monkeypatch.setattr(progress, "FIRST_LINE_AFTER_S", 0.05)
    monkeypatch.setattr(progress, "UPDATE_PERIOD_S", 0.05)
    position = [0]
    with Progress(lambda: f"t = {position[0]}", True) as shown:
        deadline = time.monotonic() + 60.0  # a loaded host may starve the printing thread: until it printed twice
        while shown.printed < 2:
            assert time.monotonic() < deadline, "fewer than 2 progress lines in 60 s"
            position[0] += 1
            time.sleep(0.01)
    lines = capsys.readouterr().err.splitlines()
    assert shown.printed == len(lines) >= 2 and all(line.startswith("t = ") for line in lines)
    assert [int(line[4:]) for line in lines] == sorted(int(line[4:]) for line in lines)


def test_disabled_starts_no_thread(capsys, monkeypatch):
    monkeypatch.setattr(progress, "FIRST_LINE_AFTER_S", 0.0)
    with Progress(lambda: "never", False) as shown:
        time.sleep(0.05)
    assert shown.printed == 0 and capsys.readouterr().err == ""
