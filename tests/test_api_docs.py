"""docs/api.md's worked example runs as written: its ```python blocks, in order, in one namespace (a notebook's
cells), in a temporary folder, with Rerun's notebook viewer replaced by a stand-in that holds what it was sent."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from hil.telemetry.recording import read_rrd
from tests.support import notebook_viewer

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "api.md"


def python_blocks(text: str) -> list[str]:
    """The ```python fenced blocks of a Markdown text, in order."""
    return re.findall(r"^```python\n(.*?)^```", text, re.S | re.M)


def test_the_doc_has_the_cells_the_example_promises():
    code = "\n".join(python_blocks(DOC.read_text()))
    for call in ("hil.load_scenario(", "hil.simulate(", "pd.DataFrame(", "hil.open_run(", ".trace()", ".trace_pandas()",
                 ".recording()", ".show()"):
        assert call in code, call


def test_the_worked_example_runs_and_shows_the_recording(tmp_path, monkeypatch, capsys):
    viewer = notebook_viewer.install(monkeypatch)
    monkeypatch.chdir(tmp_path)
    cells: dict = {}
    for i, block in enumerate(python_blocks(DOC.read_text())):
        exec(compile(block, f"{DOC}:block {i + 1}", "exec"), cells)  # noqa: S102 - the doc's own code
    printed = capsys.readouterr().out
    comparison = cells["comparison"]
    assert list(comparison.index) == ["backstepping", "cascade-pi"]
    assert list(comparison.columns) == ["rmse_speed_vs_ref_true", "load_peak_dev_true"]
    for name, result in cells["results"].items():
        assert result.report["controller"] == name and result.folder is None
        assert result.trace.num_rows == 1000  # 1 s at 1 ms
        assert comparison.loc[name, "load_peak_dev_true"] == pytest.approx(result.report["load_peak_dev_true"])
    assert "backstepping" in printed and "1000 ticks" in printed
    run = cells["run"]
    assert run.path == Path("runs/api-example") and (tmp_path / "runs/api-example/report.json").is_file()
    assert cells["speed"]["omega_m_true"].iloc[-1] == pytest.approx(cells["omega"][-1], abs=1e-9)
    shown = cells["viewer"]
    assert viewer.shown == [shown] and shown.displayed == 1
    data = tmp_path / "shown.rrd"
    data.write_bytes(shown.data())
    sent = read_rrd(data)
    assert set(sent.series) == set(cells["recording"].series)  # every recorded series reached the viewer
