"""``mavlift plot`` and the figures: what they select (pure, ``mavlift.viz.plotdata``) and that they get drawn.

A real emulator mission (the CLI, ``--emulator``) gives the run folder; its land phase is where the bridge
logs the law's output without sending it, which no figure may show as flown.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavlift.viz.plotdata import (
    PhaseSpan,
    PlotFolderError,
    folder_kind,
    mission_panels,
    phase_spans,
    read_csv,
    sent_mask,
)

pytest.importorskip("matplotlib")

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavlift", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=600)  # fmt: skip


def short_config(tmp: Path, seconds: float) -> Path:
    cfg = tmp / "short.toml"
    text = re.sub(r"(?m)^duration_s\s*=.*$", f"duration_s = {seconds}", (CONFIGS / "paper_group1.toml").read_text())
    cfg.write_text(text)
    return cfg


# --- pure selections -----------------------------------------------------------------------------------------


def test_phase_spans_are_the_contiguous_runs_of_a_phase() -> None:
    t = np.arange(7) * 0.5
    spans = phase_spans(t, ["stream", "fly", "fly", "fly", "land", "land", "hold"])
    assert spans == [PhaseSpan("stream", 0.0, 0.5), PhaseSpan("fly", 0.5, 2.0), PhaseSpan("land", 2.0, 3.0),
                     PhaseSpan("hold", 3.0, 3.0)]  # fmt: skip


def test_only_stream_and_fly_count_as_sent() -> None:
    assert sent_mask(["stream", "fly", "land", "hold", "disarm", "takeover"]).tolist() == [
        True, True, False, False, False, False]  # fmt: skip


def test_the_laws_output_is_split_into_sent_and_not_sent() -> None:
    cols = {"t": np.arange(4.0), "f1": np.array([10.0, 11.0, 147.0, 135.0]), "y1": np.zeros(4), "y1d": np.ones(4)}
    panels = mission_panels(cols, ["fly", "fly", "land", "land"])
    sent, unsent = panels["thrust"]["f1"]
    assert (sent.kind, unsent.kind) == ("sent", "unsent")
    np.testing.assert_array_equal(sent.y[:2], [10.0, 11.0])
    assert np.isnan(sent.y[2:]).all() and np.isnan(unsent.y[:2]).all()
    np.testing.assert_array_equal(unsent.y[2:], [147.0, 135.0])
    measured, target = panels["positions"]["y1"]
    assert target.kind == "target" and target.label == "y1d target" and (target.y == 1.0).all()
    assert measured.kind == "measured"


# --- real folders -------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def mission_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("mission") / "run"
    r = run_cli("mission", "run", str(CONFIGS / "paper_group1.toml"), "--emulator", "--out", str(run))
    assert r.returncode == 0, r.stdout + r.stderr
    return run


@pytest.mark.integration
def test_an_emulator_run_is_plotted_with_phases_and_not_the_unsent_land_thrust(mission_run: Path,
                                                                                tmp_path: Path) -> None:  # fmt: skip
    assert folder_kind(mission_run) == "mission"
    r = run_cli("plot", str(mission_run), "--out", str(tmp_path / "fig"))
    assert r.returncode == 0, r.stderr
    for stem in ("positions", "angles", "thrust", "attitude"):
        png = tmp_path / "fig" / f"{stem}.png"
        assert png.is_file() and png.stat().st_size > 10_000, stem
    nums, texts = read_csv(mission_run / "control.csv")
    phase = texts["phase"]
    land = np.array([p == "land" for p in phase])
    assert land.sum() > 100, "a completed mission logs its landing"
    assert {"stream", "fly", "land"} <= set(phase)
    panels = mission_panels(nums, phase)
    for col in ("f1", "f2", "phi1", "phi2"):
        fig = "thrust" if col.startswith("f") else "attitude"
        sent = next(s for s in panels[fig][col] if s.kind == "sent")
        assert np.isnan(sent.y[land]).all(), f"{col}: land-phase output drawn as sent"
        scale = 1.0 if fig == "thrust" else 180 / math.pi
        fly = np.array([p == "fly" for p in phase])
        np.testing.assert_allclose(sent.y[fly], nums[col][fly] * scale)
    # The unsent thrust is what the issue saw: the law's output while PX4 lands differs from what flew.
    unsent = next(s for s in panels["thrust"]["f1"] if s.kind == "unsent")
    assert np.isfinite(unsent.y[land]).all()


@pytest.mark.integration
def test_a_montecarlo_folder_is_plotted(tmp_path: Path) -> None:
    out = tmp_path / "mc"
    r = run_cli("montecarlo", str(short_config(tmp_path, 5.0)), "--n", "3", "--no-plots", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert not (out / "distributions.png").exists()
    r = run_cli("plot", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "distributions.png").is_file() and str(out / "distributions.png") in r.stdout


def test_a_simulation_folder_is_plotted(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    r = run_cli("simulate", str(short_config(tmp_path, 3.0)), "--law", "pd", "--out", str(out), "--no-plots")
    assert r.returncode == 0, r.stderr
    assert folder_kind(out) == "simulate"
    r = run_cli("plot", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "thrust.png").is_file() and (out / "positions.png").is_file()


@pytest.mark.parametrize("content", [None, "a,b\n1,2\n"])
def test_a_folder_with_nothing_to_plot_is_one_line_exit_2(tmp_path: Path, content: str | None) -> None:
    folder = tmp_path / "empty"
    folder.mkdir()
    if content is not None:
        (folder / "other.csv").write_text(content)
    r = run_cli("plot", str(folder))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "not a run folder: no control.csv" in r.stderr
    assert not list(folder.glob("*.png"))
    with pytest.raises(PlotFolderError):
        folder_kind(folder)
    r = run_cli("plot", str(tmp_path / "missing"))
    assert r.returncode == 2 and "not a directory" in r.stderr
