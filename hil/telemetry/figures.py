"""Static PNG figure set of a run (matplotlib, Agg): the dashboard's panels, for papers and CI artifacts.

Input is one or more runs, each a mapping signal name → (t_s, values) (hil.telemetry.signals names), e.g.
`hil.telemetry.recording.read_rrd(path).run(prefix)` or `run_from_columns(traces)` for per-tick arrays with
a shared time column.  Several runs (a `--compare`) are overlaid: one colour per run (the controller), one line
style per signal, and a legend beside the plot, not over the data (colours name the runs, black lines of each
style the signals).
Writes one PNG per panel that has data (`<panel key>.png`) and an overview of all of them
(`overview.png`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hil.telemetry import signals as sig  # noqa: E402
from hil.telemetry.recording import read_rrd  # noqa: E402

Run = Mapping[str, tuple[np.ndarray, np.ndarray]]
_STYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)))


def run_from_columns(columns: Mapping[str, np.ndarray], time_key: str = "t") -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per-tick arrays sharing `columns[time_key]` → a Run of the known telemetry signals (w_1 adds −w_1)."""
    t_s = np.asarray(columns[time_key], dtype=float)
    known = {s.name for s in sig.TIME_SERIES}
    run = {name: (t_s, np.asarray(v, dtype=float)) for name, v in columns.items() if name in known}
    if "w_1" in run:
        run["-w_1"] = (t_s, -run["w_1"][1])
    return run


def _plot_panel(ax, panel: sig.Panel, runs: Mapping[str, Run]) -> bool:
    """Draw `panel`'s signals of every run: colour C<j> for run j, line style by signal; legend outside."""
    from matplotlib.lines import Line2D

    runs_drawn: dict[str, str] = {}
    signals_drawn: dict[str, str] = {}
    for j, (label, run) in enumerate(runs.items()):
        colour = f"C{j % 10}"
        for i, name in enumerate(panel.names):
            if name not in run or not np.any(np.isfinite(run[name][1])):
                continue
            t_s, values = run[name]
            style = _STYLES[i % len(_STYLES)]
            ax.plot(t_s, values, linestyle=style, color=colour, lw=1.0)
            runs_drawn.setdefault(label, colour)
            signals_drawn.setdefault(name, style)
    if not signals_drawn:
        return False
    ax.set_title(panel.title, fontsize=9)
    ax.set_xlabel("bench time [s]", fontsize=8)
    ax.set_ylabel(panel.y_label, fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(True, alpha=0.3)
    handles = [Line2D([], [], color=colour, lw=1.5, label=label) for label, colour in runs_drawn.items() if label]
    handles += [Line2D([], [], color="black" if handles else "C0", ls=style, lw=1.0, label=name)
                for name, style in signals_drawn.items()]
    ax.legend(handles=handles, fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    return True


def write_figures(runs: Mapping[str, Run], out_dir: str | Path, *, dpi: int = 110) -> list[Path]:
    """Write `<panel key>.png` per panel with data and `overview.png`; returns the paths written."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    shown = []
    for panel in sig.PANELS:
        fig, ax = plt.subplots(figsize=(6.4, 3.6))
        if _plot_panel(ax, panel, runs):
            path = out_dir / f"{panel.key}.png"
            fig.savefig(path, dpi=dpi, bbox_inches="tight")
            written.append(path)
            shown.append(panel)
        plt.close(fig)
    if shown:
        cols = 3
        rows = -(-len(shown) // cols)
        fig, axes = plt.subplots(rows, cols, figsize=(5.0 * cols, 3.0 * rows), squeeze=False)
        for ax, panel in zip(axes.flat, shown):
            _plot_panel(ax, panel, runs)
        for ax in axes.flat[len(shown):]:
            ax.set_visible(False)
        fig.tight_layout()
        path = out_dir / "overview.png"
        fig.savefig(path, dpi=dpi, bbox_inches="tight")
        plt.close(fig)
        written.append(path)
    return written


def figures_from_rrd(rrd_path: str | Path, out_dir: str | Path, *, dpi: int = 110) -> list[Path]:
    """The figure set of a saved recording, every recorder prefix overlaid."""
    recording = read_rrd(rrd_path)
    return write_figures({p: recording.run(p) for p in recording.prefixes()}, out_dir, dpi=dpi)
