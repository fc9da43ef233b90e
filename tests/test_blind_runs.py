"""A mission flown blind (``mission.swing = "disabled"``): the law flies with th = 0, which is no measurement, so
no output may report it as one (issues 17 and 18: 0.000 swing in the table and summary.json, θ = 0 drawn as
"measured", while the plant's truth peaked at 34°). Where the run folder has the 3-D plant's truth log, that is
reported instead, labelled as the truth, on the mission's own time axis.

The flown case: configs/px4_payload.toml blind on the bundled emulator's 3-D plant (lockstep, real UDP), in process
through ``mavlift.cli.main``.
"""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

from mavlift.cli import main
from mavlift.config import load_scenario
from mavlift.sim.metrics import SWING_NOT_MEASURED, blind_swing, compute_metrics, metrics_table
from mavlift.viz.plotdata import MISSION_TIME_LABEL, NOT_MEASURED, mission_panels, read_csv

ROOT = Path(__file__).resolve().parents[1]
PAYLOAD = ROOT / "configs" / "px4_payload.toml"


@pytest.fixture(scope="module")
def blind_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, str]:
    pytest.importorskip("mujoco")
    tmp = tmp_path_factory.mktemp("blind")
    cfg = tmp / "blind.toml"
    text, n = re.subn(r'(?m)^swing = "required".*$', 'swing = "disabled"', PAYLOAD.read_text())
    assert n == 1
    cfg.write_text(text)
    run = tmp / "run"
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        # The energy law, as when these figures were set (the config's default is the payload law now: its vehicles
        # move faster past the 5 cm check of the time axes below: 5.8 cm, 1 run).
        code = main(["mission", "run", str(cfg), "--emulator", "--law", "energy", "--out", str(run)])
    assert code == 0, out.getvalue() + err.getvalue()
    return run, out.getvalue(), err.getvalue()


def _fly_window(run: Path) -> tuple[np.ndarray, dict[str, np.ndarray], float]:
    nums, texts = read_csv(run / "control.csv")
    fly = np.array([p == "fly" for p in texts["phase"]])
    origin = json.loads((run / "summary.json").read_text())["time_origin_vehicle_s"][0]
    return fly, nums, float(origin)


@pytest.mark.integration
def test_a_blind_flight_reports_no_measured_swing_and_the_plants_truth(blind_run: tuple[Path, str, str]) -> None:
    run, out, err = blind_run
    rows = {ln.split("  ")[0]: ln for ln in out.splitlines()}
    for k in (1, 2, 3):
        assert SWING_NOT_MEASURED in rows[f"peak |th{k}| [deg]"], rows[f"peak |th{k}| [deg]"]
    assert SWING_NOT_MEASURED in rows["residual |th3| after 10 s [deg]"]
    assert "0.000" not in "".join(v for k, v in rows.items() if k.startswith(("peak |th", "residual")))
    summary = json.loads((run / "summary.json").read_text())
    assert summary["peak_theta_deg"] is None and summary["peak_theta_deg_not_available"] == SWING_NOT_MEASURED
    assert summary["metrics"]["peak_theta_deg"] is None
    # The truth's peak, recomputed here from plant_truth.csv: |th3| over the flight where both cables are taut.
    truth, _ = read_csv(run / "plant_truth.csv")
    fly, nums, origin = _fly_window(run)
    t0, t1 = origin + nums["t"][fly][0], origin + nums["t"][fly][-1]
    p = load_scenario(PAYLOAD).params
    taut = (truth["cable1_len"] >= p.l1 - 0.005) & (truth["cable2_len"] >= p.l2 - 0.005)
    win = (truth["t_s"] >= t0) & (truth["t_s"] <= t1) & taut
    expect = float(np.degrees(np.abs(truth["th3"][win])).max())
    assert expect > 1.0, "the blind flight swung the payload (a lift-off with the cables taut)"
    assert summary["truth_peak_theta_deg"][2] == pytest.approx(expect, abs=1e-3)
    assert f"{expect:.3f}" in rows["peak |th3|, the 3-D plant's truth [deg]"]
    # Said once, at the start: the swing limit cannot act blind.
    notes = [ln for ln in err.splitlines() if "swing limit" in ln]
    assert len(notes) == 1 and "cannot act" in notes[0] and "not measured" in notes[0], err
    status = [ln for ln in err.splitlines() if ln.startswith("[")]
    fly = [ln for ln in status if ln.startswith("[    fly]")]
    assert fly and all("th=n/a (not measured)" in ln for ln in fly), fly[:3]
    # No measured angles in any status line; the swing observer's estimate, labelled "observer th=(...)", shows once
    # it has tracked for its converge_s (docs/observer.md), with any law.
    assert not any(re.search(r"(?<!observer )th=\(", ln) for ln in status), [ln for ln in status if "th=(" in ln][:3]


@pytest.mark.integration
def test_a_blind_flights_angle_figure_draws_the_truth_on_the_missions_time_axis(blind_run: tuple[Path, str, str],
                                                                                tmp_path: Path) -> None:  # fmt: skip
    from mavlift.viz.animdata import folder_scenes
    from mavlift.viz.plots import _blind_angles, plot_folder

    run, _, _ = blind_run
    fly, nums, _ = _fly_window(run)
    measured, truth = _blind_angles(run, nums["t"])
    assert measured is False and truth is not None
    panels = mission_panels(nums, ["fly"] * len(nums["t"]), swing_measured=measured, truth_deg=truth)
    for k in (1, 2, 3):
        (line,) = panels["angles"][f"theta{k}"]
        assert line.kind == "truth" and "truth" in line.label and "measured" not in line.label.replace("not measured",
                                                                                                        "")  # fmt: skip
        assert np.isfinite(line.y).sum() > 100
    # One time origin: the truth, moved onto control.csv's axis, puts each vehicle where control.csv has it.
    (scene,) = folder_scenes(run)
    assert scene.time_label == MISSION_TIME_LABEL
    t = nums["t"][fly]
    for i, (z_col, y_col) in enumerate((("z1", "y1"), ("z2", "y2"))):
        z_truth = np.interp(t, scene.t_s, scene.uav[:, i, 1])
        y_truth = np.interp(t, scene.t_s, scene.uav[:, i, 0])
        # Regression: the truth's figures counted from the plant's start, 4-15 s before control.csv's t = 0.
        assert np.abs(z_truth - nums[z_col][fly]).max() < 0.05, z_col
        assert np.abs(y_truth - nums[y_col][fly]).max() < 0.05, y_col
    written = plot_folder(run, tmp_path)
    assert (tmp_path / "angles.png") in written


def test_blind_metrics_are_not_available_with_the_reason_never_zero() -> None:
    t = np.linspace(0.0, 20.0, 201)
    q = np.zeros((t.size, 7))  # what a blind flight logs: th = 0
    m = blind_swing(compute_metrics(t, q, np.zeros(4), np.zeros(4)))
    assert m.peak_theta_deg is None and m.residual_swing_deg is None
    assert m.not_available["peak_theta_deg"] == SWING_NOT_MEASURED
    table = metrics_table({"energy": m})
    assert "truth" not in table  # no truth log: no truth row
    line = next(ln for ln in table.splitlines() if ln.startswith("peak |th3| [deg]"))
    assert line.endswith(f"n/a ({SWING_NOT_MEASURED})"), line
    with_truth = metrics_table({"energy": blind_swing(compute_metrics(t, q, np.zeros(4), np.zeros(4)), (1, 2, 34.0))})
    assert "peak |th3|, the 3-D plant's truth [deg]" in with_truth and "34.000" in with_truth


def test_a_blind_flights_angles_without_truth_say_not_measured() -> None:
    cols = {"t": np.arange(3.0), "theta1": np.zeros(3), "theta2": np.zeros(3), "theta3": np.zeros(3)}
    panels = mission_panels(cols, ["fly"] * 3, swing_measured=False)
    for k in (1, 2, 3):
        (line,) = panels["angles"][f"theta{k}"]
        assert line.kind == "absent" and NOT_MEASURED in line.label and np.isnan(line.y).all()
    measured = mission_panels(cols, ["fly"] * 3)
    assert measured["angles"]["theta1"][0].kind == "measured"


def test_the_unsent_output_stays_inside_the_flown_axis() -> None:
    from mavlift.viz.plotdata import fit_panel

    cols = {"t": np.arange(6.0), "f1": np.array([16.0, 17.0, 18.0, 17.5, 29.0, 5.0])}
    (lo, hi), drawn = fit_panel(mission_panels(cols, ["fly"] * 3 + ["land"] * 3)["thrust"]["f1"])
    assert lo < 16.0 and 18.0 < hi < 29.0  # the axis fits what flew
    unsent = next(s for s in drawn if s.kind == "unsent")
    y = unsent.y[np.isfinite(unsent.y)]
    assert ((y >= lo) & (y <= hi)).all() and 17.5 in y  # nothing drawn off the axes, the rest still drawn
    assert "up to 29" in unsent.label and "down to 5" in unsent.label
