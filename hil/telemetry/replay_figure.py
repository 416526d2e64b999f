"""The figure of a replay (matplotlib, Agg): logged and replayed values of each signal over bench time,
and their difference in LSB of the wire, with the first divergent tick marked."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def write_replay_figure(path: str | Path, *, title: str, signals: Sequence[str], units: Sequence[str],
                        lsb: Sequence[float], t_s: np.ndarray, logged: np.ndarray, replayed: np.ndarray,
                        first_divergent_t_s: float | None, dpi: int = 110) -> Path:
    """Write one PNG: a panel per signal (logged solid, replayed dashed) and a panel of replayed − logged
    in LSB; a vertical line at `first_divergent_t_s` when there is one. Returns the path written."""
    path = Path(path)
    n = len(signals)
    fig, axes = plt.subplots(n + 1, 1, figsize=(9.0, 2.0 * (n + 1) + 0.6), sharex=True)
    delta_lsb = (replayed - logged) / np.asarray(lsb)
    for j, (name, unit) in enumerate(zip(signals, units)):
        ax = axes[j]
        ax.plot(t_s, logged[:, j], "-", color="C0", lw=1.2, label=f"{name} logged")
        ax.plot(t_s, replayed[:, j], "--", color="C1", lw=1.0, label=f"{name} replayed")
        ax.set_ylabel(f"{name} [{unit}]", fontsize=8)
    ax = axes[n]
    for j, name in enumerate(signals):
        ax.plot(t_s, delta_lsb[:, j], lw=0.9, color=f"C{j + 2}", label=f"Δ{name}")
    ax.set_ylabel("replayed − logged [LSB]", fontsize=8)
    ax.set_xlabel("bench time [s]", fontsize=8)
    for ax in axes:
        if first_divergent_t_s is not None:
            ax.axvline(first_divergent_t_s, color="red", lw=0.8, ls=":", label="first divergence")
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=6, loc="best")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
