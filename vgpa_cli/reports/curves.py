"""The generic training curve of each run: high- and low-level success per epoch (PNG).

One figure per run in the database, from `Store.epochs_frame()`; the Fig. 2/3 comparisons
across methods and seeds live in their own modules.
"""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", name).strip("-") or "run"


def curve_path(out: str | Path, run_id: int, name: str) -> Path:
    """Where a run's training curve is written: `out/curves/run-<id>-<name>.png`."""
    return Path(out) / "curves" / f"run-{int(run_id)}-{_slug(name)}.png"


def write_run_curves(epochs: pd.DataFrame, out: str | Path) -> list[Path]:
    """Write `out/curves/run-<id>-<name>.png` for every run with epochs; returns the paths."""
    if epochs.empty:
        return []
    d = Path(out) / "curves"
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    for run_id, g in epochs.groupby("run_id"):
        g = g.sort_values("epoch")
        name = str(g["name"].iloc[0])
        fig, ax = plt.subplots(figsize=(6, 3.6), dpi=110)
        ax.plot(g["epoch"], 100 * g["high_success"], marker=".", label="high level (harvest)")
        ax.plot(g["epoch"], 100 * g["low_success"], marker=".", label="low level (options)")
        ax.set_xlabel("epoch")
        ax.set_ylabel("success (%)")
        ax.set_ylim(-2, 102)
        ax.set_title(f"run {run_id}: {name} ({g['method'].iloc[0]})", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, loc="lower right")
        fig.tight_layout()
        path = curve_path(out, run_id, name)
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths
