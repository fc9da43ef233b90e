"""Figures like the paper's Figs. 2-4: positions, angles, thrust and attitude over time, laws overlaid.

matplotlib is an optional dependency (``pip install 'mavlift[plots]'``); ``plots_available`` says whether it
is there, and nothing else in mavlift imports it.
"""

from __future__ import annotations

import csv
import importlib.util
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from mavlift.model.params import FloatArray

#: Panels per figure: (file stem, title, [(csv column, label, scale)], y label).
FIGURES: tuple[tuple[str, str, tuple[tuple[str, str, float], ...], str], ...] = (
    ("positions", "UAV positions", (("y1", "y1", 1.0), ("z1", "z1", 1.0), ("y2", "y2", 1.0), ("z2", "z2", 1.0)), "m"),
    ("angles", "Cable and payload angles",
     (("theta1", "θ1", 180 / np.pi), ("theta2", "θ2", 180 / np.pi), ("theta3", "θ3", 180 / np.pi)), "deg"),
    ("thrust", "Thrust", (("f1", "f1", 1.0), ("f2", "f2", 1.0)), "N"),
    ("attitude", "Desired attitude", (("phi1", "φ1", 180 / np.pi), ("phi2", "φ2", 180 / np.pi)), "deg"),
)  # fmt: skip


def plots_available() -> bool:
    return importlib.util.find_spec("matplotlib") is not None


def read_csv_columns(path: Path) -> dict[str, FloatArray]:
    """A run CSV as {column: array}; tolerates a last line cut short by a killed writer."""
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return {}
    head, body = rows[0], rows[1:]
    body = [r for r in body if len(r) == len(head)]
    cols: dict[str, FloatArray] = {}
    for j, name in enumerate(head):
        try:
            cols[name] = np.array([float(r[j]) for r in body])
        except ValueError:
            continue
    return cols


def plot_runs(runs: Mapping[str, Mapping[str, FloatArray]], out_dir: Path, title: str = "") -> list[Path]:
    """One PNG per figure in ``out_dir`` from {law: {column: array}}; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for stem, fig_title, panels, unit in FIGURES:
        present = [p for p in panels if any(p[0] in cols for cols in runs.values())]
        if not present:
            continue
        fig, axes = plt.subplots(len(present), 1, figsize=(8, 2.2 * len(present)), sharex=True, squeeze=False)
        for ax, (col, label, scale) in zip(axes[:, 0], present, strict=True):
            for law, cols in runs.items():
                if col in cols and "t" in cols:
                    ax.plot(cols["t"], cols[col] * scale, label=law, linewidth=1.1)
            ax.set_ylabel(f"{label} [{unit}]")
            ax.grid(alpha=0.3)
        axes[0, 0].legend(loc="best", fontsize=8)
        axes[-1, 0].set_xlabel("t [s]")
        fig.suptitle(f"{title} — {fig_title}" if title else fig_title)
        fig.tight_layout()
        path = out_dir / f"{stem}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written
