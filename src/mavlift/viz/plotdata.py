"""What a figure shows, as pure functions of a run folder's data (``plots.py`` only draws it).

A folder is one of four kinds (``folder_kind``): a mission run (``control.csv``, one row per control step
with its ``phase``), a simulation (one CSV per law, the simulator's columns), a Monte Carlo study
(``samples.csv``) or a 3-D plant's truth log alone (``plant_truth.csv``, drawn by ``animation.py`` only).
For a mission the law's output is split by what happened to it: in the phases of
``SENT_PHASES`` the setpoints went to the vehicles; in the others (``land``, ``hold``, ``disarm``) the bridge
goes on computing and logging the law, but PX4 flies its own mode and nothing is sent, so a figure must not
show that output as flown (issue 13.5: AUTO.LAND's unsent thrust once read as a 147 N spike).
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from mavlift.errors import MavliftError
from mavlift.model.params import FloatArray

#: Mission phases whose setpoints were sent: streamed before the switch to OFFBOARD, then flown in it (the
#: tension-up and the set-down send their own controller's, which control.csv logs as u, f and phi).
SENT_PHASES: tuple[str, ...] = ("stream", "tension", "fly", "set-down")

#: The time axis of every figure of a mission run (control.csv's t; the 3-D plant's truth is put on it through
#: summary.json's ``time_origin_vehicle_s``, so a lift-off is at the same t in every figure).
MISSION_TIME_LABEL = "t [s] (vehicle time from the first logged control step)"

#: The target column of each position column in control.csv.
TARGET_OF: dict[str, str] = {"y1": "y1d", "z1": "z1d", "y2": "y2d", "z2": "z2d"}

#: The simulator's first columns: how a simulation CSV is told from any other CSV.
_SIM_HEAD = ("t", "y1", "z1", "y2", "z2")

FolderKind = Literal["mission", "simulate", "montecarlo", "plant"]


class PlotFolderError(MavliftError, ValueError):
    """A folder that holds nothing ``mavlift plot`` can draw."""


def read_csv(path: Path) -> tuple[dict[str, FloatArray], dict[str, list[str]]]:
    """A CSV as ({numeric column: array}, {text column: values}); a last line cut short by a killed writer
    is dropped, and an empty cell reads NaN."""
    with path.open(newline="") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        return {}, {}
    head, body = rows[0], [r for r in rows[1:] if len(r) == len(rows[0])]
    nums: dict[str, FloatArray] = {}
    texts: dict[str, list[str]] = {}
    for j, name in enumerate(head):
        cells = [r[j] for r in body]
        try:
            nums[name] = np.array([float(c) if c != "" else math.nan for c in cells])
        except ValueError:
            texts[name] = cells
    return nums, texts


def _is_sim_csv(path: Path) -> bool:
    with path.open(newline="") as fh:
        head = next(csv.reader(fh), [])
    return tuple(head[: len(_SIM_HEAD)]) == _SIM_HEAD


def folder_kind(folder: Path) -> FolderKind:
    """What ``folder`` holds; PlotFolderError (one line, naming what is missing) if nothing to plot."""
    if not folder.is_dir():
        raise PlotFolderError(f"{folder}: not a directory")
    if (folder / "control.csv").is_file():
        return "mission"
    if (folder / "samples.csv").is_file():
        return "montecarlo"
    if any(_is_sim_csv(p) for p in folder.glob("*.csv")):
        return "simulate"
    if (folder / "plant_truth.csv").is_file():  # a 3-D plant's truth log alone (python -m sim_plant.px4_sim)
        return "plant"
    raise PlotFolderError(f"{folder}: not a run folder: no control.csv (mission), samples.csv (montecarlo), "
                          "simulation CSV (columns t, y1, z1, ...) or plant_truth.csv (3-D plant)")  # fmt: skip


def simulation_runs(folder: Path) -> dict[str, dict[str, FloatArray]]:
    """{law: columns} of a simulation folder's CSVs (the file stem is the law's name)."""
    return {p.stem: read_csv(p)[0] for p in sorted(folder.glob("*.csv")) if _is_sim_csv(p)}


# --- a mission's phases -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PhaseSpan:
    """One stretch of a mission in one phase, [t0_s, t1_s) (t1_s: the next span's start, or the last row)."""

    phase: str
    t0_s: float
    t1_s: float


def phase_spans(t: FloatArray, phase: Sequence[str]) -> list[PhaseSpan]:
    """The contiguous runs of equal phase, in order."""
    spans: list[PhaseSpan] = []
    i = 0
    for name, group in itertools.groupby(phase):
        n = len(list(group))
        spans.append(PhaseSpan(name, float(t[i]), float(t[min(i + n, len(t) - 1)])))
        i += n
    return spans


def sent_mask(phase: Sequence[str]) -> np.ndarray:
    """True for the rows whose setpoints were sent to the vehicles (``SENT_PHASES``)."""
    return np.array([p in SENT_PHASES for p in phase], dtype=bool)


@dataclass(frozen=True)
class Series:
    """One line of a panel: ``y`` is NaN where the line has no point, ``kind`` says how it is drawn."""

    label: str
    y: FloatArray
    kind: Literal["measured", "sent", "unsent", "target", "truth", "absent"]  # absent: nothing to draw, say why


def split_sent(y: FloatArray, sent: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """(y where sent, NaN elsewhere; y where not sent, NaN elsewhere)."""
    return np.where(sent, y, np.nan), np.where(sent, np.nan, y)


#: What an angle panel of a blind flight says instead of a curve.
NOT_MEASURED = 'not measured (mission.swing = "disabled")'


def mission_panels(cols: Mapping[str, FloatArray], phase: Sequence[str], *, swing_measured: bool = True,
                   truth_deg: Mapping[str, FloatArray] | None = None
                   ) -> dict[str, dict[str, list[Series]]]:  # fmt: skip
    """What each mission figure draws: {figure stem: {panel column: [Series]}}.

    Positions and angles are measured in every phase (the state the vehicles flew), positions with their
    targets. Thrust and attitude are the law's output: drawn as sent in ``SENT_PHASES`` and, separately, as
    "not sent" in the others, where PX4 flew its own mode. A blind flight (``swing_measured`` False,
    ``mission.swing = "disabled"``) logged th = 0, which is no measurement: its angle panels draw the plant's
    truth where given (``truth_deg`` {theta1..3: [deg] on ``cols["t"]``, ``animdata.truth_angles_deg``}), labelled so,
    else say "not measured"."""
    sent = sent_mask(phase)
    deg = 180.0 / math.pi
    figures: dict[str, dict[str, list[Series]]] = {"positions": {}, "angles": {}, "thrust": {}, "attitude": {}}
    for c in ("y1", "z1", "y2", "z2"):
        if c in cols:
            lines = [Series(f"{c} measured", cols[c], "measured")]
            if TARGET_OF[c] in cols:
                lines.append(Series(f"{TARGET_OF[c]} target", cols[TARGET_OF[c]], "target"))
            figures["positions"][c] = lines
    for i in (1, 2, 3):
        c = f"theta{i}"
        if c not in cols:
            continue
        if swing_measured:
            figures["angles"][c] = [Series(f"θ{i} measured", cols[c] * deg, "measured")]
        elif truth_deg is not None and c in truth_deg:
            figures["angles"][c] = [Series(f"θ{i}, the 3-D plant's truth (not measured by the bridge)", truth_deg[c],
                                           "truth")]  # fmt: skip
        else:
            figures["angles"][c] = [Series(f"θ{i} {NOT_MEASURED}", np.full(len(cols[c]), np.nan), "absent")]
    for fig, names, scale in (("thrust", ("f1", "f2"), 1.0), ("attitude", ("phi1", "phi2"), deg)):
        for c in names:
            if c in cols:
                on, off = split_sent(cols[c] * scale, sent)
                label = c.replace("phi", "φ")
                figures[fig][c] = [Series(f"{label} sent", on, "sent"), Series(f"{label} not sent (PX4 flies)", off,
                                                                               "unsent")]  # fmt: skip
    return {k: v for k, v in figures.items() if v}


def fit_panel(lines: Sequence[Series]) -> tuple[tuple[float, float] | None, list[Series]]:
    """A panel's y range and its lines as drawn in it. The range fits what flew (every line but the unsent output,
    padded); the unsent output (AUTO.LAND's, not flown) stays inside it: its points beyond the range are left out,
    and its label gives how far it went (it ran off the axes during landing)."""
    flown = [ln.y[np.isfinite(ln.y)] for ln in lines if ln.kind not in ("unsent", "absent")]
    flown = [v for v in flown if v.size]
    if not flown:
        return None, list(lines)
    lo, hi = min(float(v.min()) for v in flown), max(float(v.max()) for v in flown)
    pad = max(0.1 * (hi - lo), 0.05 * max(abs(lo), abs(hi)), 1e-3)
    lo, hi = lo - pad, hi + pad
    drawn = []
    for ln in lines:
        y = ln.y
        off = ln.kind == "unsent" and bool(np.any(np.isfinite(y) & ((y < lo) | (y > hi))))
        if off:
            seen = y[np.isfinite(y)]
            beyond = [f"up to {seen.max():.3g}"] if seen.max() > hi else []
            beyond += [f"down to {seen.min():.3g}"] if seen.min() < lo else []
            label = f"{ln.label}; leaves the axis, {' and '.join(beyond)}"
            ln = Series(label, np.where((y >= lo) & (y <= hi), y, np.nan), ln.kind)
        drawn.append(ln)
    return (lo, hi), drawn


# --- a Monte Carlo study -------------------------------------------------------------------------------------


def montecarlo_samples(folder: Path) -> dict[str, dict[str, FloatArray]]:
    """{law: {column: array}} of a Monte Carlo folder's samples.csv (settling time NaN where a run never
    settled)."""
    nums, texts = read_csv(folder / "samples.csv")
    if "law" not in texts or "peak_theta3_deg" not in nums:
        raise PlotFolderError(f"{folder / 'samples.csv'}: not a Monte Carlo samples file (no law, peak_theta3_deg)")
    laws = np.array(texts["law"])
    return {law: {k: v[laws == law] for k, v in nums.items()} for law in dict.fromkeys(texts["law"])}
