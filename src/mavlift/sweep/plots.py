"""``mavlift plot SWEEP_DIR``: a sweep's figures from its store, in ``mavlift.viz.plots``' style (matplotlib, Agg).

One figure per axis (``sweep_AXIS.png``): for each of the table's metrics a strip of the runs' values over the
axis' values (each run a point, its median a bar), the runs without success drawn as crosses; and
``worst_runs.txt``: the worst runs with their folders (``report.worst_table``).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from mavlift.sweep.report import TABLE_METRICS, value_key, worst_table
from mavlift.sweep.store import STORE_NAME, open_store
from mavlift.viz.plots import _pyplot


def is_sweep_folder(folder: Path) -> bool:
    return (Path(folder) / STORE_NAME).exists()


def plot_sweep(folder: Path, out_dir: Path | None = None) -> list[Path]:
    """The figures of the sweep in ``folder`` into ``out_dir`` (default: the folder); their paths."""
    folder = Path(folder)
    out_dir = Path(out_dir) if out_dir is not None else folder
    out_dir.mkdir(parents=True, exist_ok=True)
    with open_store(folder / STORE_NAME) as store:
        rows = store.rows()
        axes = list((store.meta("spec") or {}).get("axes") or [])
    plt = _pyplot()
    paths = []
    for axis in axes or ["(all)"]:
        labels = sorted({value_key(r["values"].get(axis)) for r in rows}) if axes else ["all"]
        fig, panels = plt.subplots(1, len(TABLE_METRICS), figsize=(4.2 * len(TABLE_METRICS), 3.6))
        for ax, (col, head) in zip(np.atleast_1d(panels), TABLE_METRICS, strict=True):
            for i, lab in enumerate(labels):
                rs = [r for r in rows if not axes or value_key(r["values"].get(axis)) == lab]
                for ok, marker in ((True, "o"), (False, "x")):
                    ys = [r[col] for r in rs if isinstance(r.get(col), int | float) and bool(r["success"]) == ok]
                    if ys:
                        jitter = np.linspace(-0.15, 0.15, len(ys)) if len(ys) > 1 else np.zeros(1)
                        ax.scatter(i + jitter, ys, marker=marker, s=18, alpha=0.7,
                                   color="tab:blue" if ok else "tab:red",
                                   label=("success" if ok else "no success") if i == 0 else None)  # fmt: skip
                vals = [r[col] for r in rs if isinstance(r.get(col), int | float)]
                if vals:
                    ax.hlines(float(np.median(vals)), i - 0.3, i + 0.3, color="k", lw=1.5)
                failed = sum(r["status"] == "failed" for r in rs)
                if failed:
                    ax.annotate(f"{failed} failed", (i, 0), xycoords=("data", "axes fraction"), ha="center",
                                va="bottom", fontsize=7, color="tab:red")  # fmt: skip
            ax.set_xticks(range(len(labels)), labels, rotation=20 if max(map(len, labels)) > 6 else 0, fontsize=8)
            ax.set_xlabel(axis)
            ax.set_ylabel(head)
            ax.grid(alpha=0.3)
        np.atleast_1d(panels)[0].legend(fontsize=8)
        fig.suptitle(f"sweep over {axis}: each run a point, its median a bar ({len(rows)} runs)")
        fig.tight_layout()
        path = out_dir / f"sweep_{re.sub(r'[^A-Za-z0-9_.-]', '_', axis)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    worst = out_dir / "worst_runs.txt"
    worst.write_text(worst_table(rows, n=10) + "\n")
    paths.append(worst)
    return paths
