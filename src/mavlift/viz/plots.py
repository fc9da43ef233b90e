"""Figures like the paper's Figs. 2-4: positions, angles, thrust and attitude over time, laws overlaid; a
mission's figures with its phases, targets and only the setpoints it sent drawn as flown; a Monte Carlo
study's distributions. What each figure shows is chosen in ``plotdata.py`` (pure, tested); this draws it.

matplotlib is an optional dependency (``pip install 'mavlift[plots]'``); ``plots_available`` says whether it
is there, and nothing else in mavlift imports it.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from mavlift.model.params import FloatArray
from mavlift.viz.animdata import truth_angles_deg
from mavlift.viz.plotdata import (
    MISSION_TIME_LABEL,
    PlotFolderError,
    fit_panel,
    folder_kind,
    mission_panels,
    montecarlo_samples,
    phase_spans,
    read_csv,
    simulation_runs,
)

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
    """A run CSV's numeric columns as {column: array}; tolerates a last line cut short by a killed writer."""
    return read_csv(path)[0]


def _pyplot():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_runs(runs: Mapping[str, Mapping[str, FloatArray]], out_dir: Path, title: str = "",
              targets: Mapping[str, float] | None = None) -> list[Path]:  # fmt: skip
    """One PNG per figure in ``out_dir`` from {law: {column: array}} (laws overlaid, a legend on every panel,
    ``targets`` {position column: value [m]} dashed); returns the files written."""
    plt = _pyplot()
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
            if targets is not None and col in targets:
                ax.axhline(targets[col] * scale, color="k", linestyle="--", linewidth=0.9, label=f"{col} target")
            ax.set_ylabel(f"{label} [{unit}]")
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=7)
        axes[-1, 0].set_xlabel("t [s]")
        fig.suptitle(f"{title} — {fig_title}" if title else fig_title)
        fig.tight_layout()
        path = out_dir / f"{stem}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


#: Shading of each mission phase (any other phase is grey).
PHASE_COLOURS: dict[str, str] = {"stream": "#9ecae1", "tension": "#bcbddc", "fly": "#a1d99b", "set-down": "#dadaeb",
                                 "takeover": "#c7e9c0", "land": "#fdae6b", "hold": "#fc9272",
                                 "disarm": "#d9d9d9"}  # fmt: skip
_STYLE = {
    "measured": {"linewidth": 1.1},
    "sent": {"linewidth": 1.1},
    "unsent": {"linewidth": 0.9, "color": "0.6", "linestyle": ":"},
    "target": {"linewidth": 0.9, "color": "k", "linestyle": "--"},
    "truth": {"linewidth": 1.1, "color": "tab:purple"},
}
_TITLES = {"positions": ("UAV positions", "m"), "angles": ("Cable and payload angles", "deg"),
           "thrust": ("Thrust (Remark 1)", "N"), "attitude": ("Desired attitude (Remark 1)", "deg")}  # fmt: skip


def plot_mission(cols: Mapping[str, FloatArray], phase: Sequence[str], out_dir: Path, title: str = "", *,
                 swing_measured: bool = True,
                 truth_deg: Mapping[str, FloatArray] | None = None) -> list[Path]:  # fmt: skip
    """A mission's figures from its control.csv: phases shaded, the law's output split into sent and not sent
    (``plotdata.mission_panels``, which also says what a blind flight's angle panels show), targets dashed, a
    legend on every panel and one of the phases."""
    from matplotlib.patches import Patch

    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    t = cols["t"]
    spans = phase_spans(t, phase)
    shown = list(dict.fromkeys(s.phase for s in spans))
    phase_handles = [Patch(color=PHASE_COLOURS.get(p, "#eeeeee"), alpha=0.5, label=f"phase: {p}") for p in shown]
    written = []
    for stem, panels in mission_panels(cols, phase, swing_measured=swing_measured, truth_deg=truth_deg).items():
        fig_title, unit = _TITLES[stem]
        fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.2 * len(panels) + 0.5), sharex=True, squeeze=False)
        for ax, (col, lines) in zip(axes[:, 0], panels.items(), strict=True):
            for span in spans:
                ax.axvspan(span.t0_s, span.t1_s, color=PHASE_COLOURS.get(span.phase, "#eeeeee"), alpha=0.35, lw=0)
            ylim, lines = fit_panel(lines)
            for line in lines:
                if line.kind == "absent":  # nothing was measured: say so, draw no curve
                    ax.text(0.5, 0.5, line.label, transform=ax.transAxes, ha="center", va="center", fontsize=10,
                            color="0.3")  # fmt: skip
                elif np.isfinite(line.y).any():
                    ax.plot(t, line.y, label=line.label, **_STYLE[line.kind])  # type: ignore[arg-type]
            if ylim is not None:  # the axis fits what flew (``fit_panel``)
                ax.set_ylim(*ylim)
            ax.set_ylabel(f"{col} [{unit}]")
            ax.grid(alpha=0.3)
            if ax.get_legend_handles_labels()[0]:
                ax.legend(loc="best", fontsize=7)
        axes[-1, 0].set_xlabel(MISSION_TIME_LABEL)
        fig.legend(handles=phase_handles, loc="lower center", ncol=len(phase_handles), fontsize=7, frameon=False)
        fig.suptitle(f"{title} — {fig_title}" if title else fig_title)
        fig.tight_layout(rect=(0, 0.04, 1, 1))
        path = out_dir / f"{stem}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def plot_montecarlo(samples: Mapping[str, Mapping[str, FloatArray]], out_dir: Path, title: str = "") -> list[Path]:
    """Histograms of a Monte Carlo study, laws overlaid: settling time (the runs that settled) and peak |th3|."""
    plt = _pyplot()
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for law, cols in samples.items():
        settle = cols["settling_5cm_s"][np.isfinite(cols["settling_5cm_s"])]
        n = len(cols["peak_theta3_deg"])
        axes[0].hist(settle, bins=30, alpha=0.5, label=f"{law} ({len(settle)} of {n} settled)")
        axes[1].hist(cols["peak_theta3_deg"], bins=30, alpha=0.5, label=f"{law} ({n} runs)")
    axes[0].set_xlabel("settling time, 5 cm band [s]")
    axes[1].set_xlabel("peak |θ3| [deg]")
    for ax in axes:
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"{title}: Monte Carlo over plant parameters (gains unchanged)" if title else "Monte Carlo")
    fig.tight_layout()
    path = out_dir / "distributions.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return [path]


def _blind_angles(folder: Path, t: FloatArray) -> tuple[bool, dict[str, FloatArray] | None]:
    """(whether the mission measured its swing, the 3-D plant's truth angles on control.csv's ``t`` for a blind
    one whose folder has the truth log and its time origin, else None)."""
    from mavlift.viz.animdata import TRUTH_FILE, mission_swing, run_params, run_time_origin_s

    if mission_swing(folder) != "disabled":
        return True, None
    origin = run_time_origin_s(folder)
    if origin is None or not (folder / TRUTH_FILE).is_file():
        return False, None
    p = run_params(folder)
    truth = truth_angles_deg(t, read_csv(folder / TRUTH_FILE)[0], origin, None if p is None else (p.l1, p.l2))
    return False, truth or None


def plot_folder(folder: Path, out_dir: Path | None = None) -> list[Path]:
    """The figures of whatever run folder ``folder`` is (``plotdata.folder_kind``); PlotFolderError if none."""
    kind = folder_kind(folder)
    out = out_dir if out_dir is not None else folder
    if kind == "mission":
        nums, texts = read_csv(folder / "control.csv")
        if "t" not in nums or len(nums["t"]) == 0:
            raise PlotFolderError(f"{folder / 'control.csv'}: no control steps logged (the run ended before flight)")
        phase = texts.get("phase", ["fly"] * len(nums["t"]))
        measured, truth = _blind_angles(folder, nums["t"])
        return plot_mission(nums, phase, out, title=folder.name, swing_measured=measured, truth_deg=truth)
    if kind == "montecarlo":
        return plot_montecarlo(montecarlo_samples(folder), out, title=folder.name)
    if kind == "plant":  # a truth log alone: its pictures are the animation's (``animation.animate_folder``)
        return []
    return plot_runs(simulation_runs(folder), out, title=folder.name)
