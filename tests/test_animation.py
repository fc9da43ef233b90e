"""The animation and the cable tensions of ``mavlift plot``: what is drawn where (the artists' data, not pixels),
the GIF's frames, the 7-DOF model's tensions against closed forms, and the command's answers to bad input.

Folders: a real offline ``mavlift simulate`` run, and a synthetic ``plant_truth.csv`` with known geometry (one
cable taut, then slack; one vehicle pitched).
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mavlift.frames import dcm_to_quaternion
from mavlift.model.params import PlantParams
from mavlift.model.tension import cable_ends, cable_tensions
from mavlift.viz.animdata import (
    _TRUTH_NEEDS,
    ROTOR_HALF_M,
    NoAnimationDataError,
    folder_scenes,
    frame_rows,
    model_scene,
)
from mavlift.viz.plotdata import read_csv

pytest.importorskip("matplotlib")
Image = pytest.importorskip("PIL.Image")

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
P = PlantParams(m1=10.0, m2=10.0, m3=5.0, l0=2.0, l1=8.0, l2=8.0, l3=3.0, g=9.8)


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavlift", *args], capture_output=True, text=True, cwd=ROOT,
                          timeout=300)  # fmt: skip


def config(tmp: Path, seconds: float, start: tuple[float, float, float, float] | None = None) -> Path:
    text = re.sub(r"(?m)^duration_s\s*=.*$", f"duration_s = {seconds}", (CONFIGS / "paper_group1.toml").read_text())
    if start is not None:
        for name, v in zip(("y1", "z1", "y2", "z2"), start, strict=True):
            text = re.sub(rf"(?m)^{name}\s*=.*$", f"{name} = {v}", text, count=1)  # [start] comes before [target]
    cfg = tmp / "cfg.toml"
    cfg.write_text(text)
    return cfg


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real offline run of group 1 (3 s, PD) with its summary.json, no figures yet."""
    tmp = tmp_path_factory.mktemp("sim")
    out = tmp / "run"
    r = run_cli("simulate", str(config(tmp, 3.0)), "--law", "pd", "--out", str(out), "--no-plots")
    assert r.returncode == 0, r.stderr
    return out


# --- the 7-DOF model's tensions ------------------------------------------------------------------------------


def test_at_the_hanging_equilibrium_each_cable_carries_half_the_payloads_weight() -> None:
    t = np.linspace(0.0, 1.0, 11)
    q = np.tile([2.0, 10.0, 4.0, 10.0, 0.0, 0.0, 0.0], (11, 1))
    T = cable_tensions(t, q, np.zeros((11, 7)), P)
    np.testing.assert_allclose(T, P.m3 * P.g / 2, rtol=1e-12)


def test_climbing_at_a_steady_acceleration_loads_each_cable_with_half_of_m3_times_g_plus_a() -> None:
    a = 1.5
    t = np.linspace(0.0, 2.0, 41)
    q = np.tile([2.0, 10.0, 4.0, 10.0, 0.0, 0.0, 0.0], (len(t), 1))
    q_dot = np.zeros_like(q)
    q[:, 1] += 0.5 * a * t**2
    q[:, 3] += 0.5 * a * t**2
    q_dot[:, 1] = q_dot[:, 3] = a * t
    np.testing.assert_allclose(cable_tensions(t, q, q_dot, P), P.m3 * (P.g + a) / 2, rtol=1e-9)


def test_accelerating_sideways_the_cables_lean_back_and_carry_half_of_m3_times_the_combined_acceleration() -> None:
    """The accelerating pendulum: cables (parallel, so th2 = -th1 in the mirrored convention) and payload at
    atan(a/g) behind the vertical, tension m3 sqrt(a^2 + g^2) / 2 each."""
    a = 3.0
    alpha = math.atan2(a, P.g)
    t = np.linspace(0.0, 2.0, 41)
    q = np.tile([2.0, 10.0, 4.0, 10.0, -alpha, alpha, -alpha], (len(t), 1))
    q_dot = np.zeros_like(q)
    q[:, 0] += 0.5 * a * t**2
    q[:, 2] += 0.5 * a * t**2
    q_dot[:, 0] = q_dot[:, 2] = a * t
    np.testing.assert_allclose(cable_tensions(t, q, q_dot, P), P.m3 * math.hypot(a, P.g) / 2, rtol=1e-9)


def test_a_real_run_resting_at_its_target_shows_the_hanging_tension(tmp_path: Path) -> None:
    """An offline run started at the targets (plumb cables, at rest): the animation's tension is m3 g / 2."""
    from mavlift.config import load_scenario
    from mavlift.sim import simulate
    from mavlift.sim.result import CSV_COLUMNS

    scenario = load_scenario(config(tmp_path, 1.0, start=(2.0, 10.0, 4.0, 10.0)))
    table = simulate(scenario, "pd").table()
    scene = model_scene({c: table[:, j] for j, c in enumerate(CSV_COLUMNS)}, scenario.params, "pd")
    assert scene.tension_n is not None and len(scene.t_s) > 10
    np.testing.assert_allclose(scene.tension_n, 0.5 * 5.0 * 9.8, rtol=1e-6)


def test_the_tensions_of_a_real_run_match_the_models_own_accelerations(sim_run: Path) -> None:
    """The finite-difference load (what the figure draws) against p_ddot = J q_ddot + J_dot q_dot with q_ddot from
    the model's forward dynamics and the logged forces (group 1 is unclipped)."""
    from mavlift.model import control_vector, forward_dynamics, payload_jacobian

    cols, _ = read_csv(sim_run / "pd.csv")
    assert not cols["clip_flags"].any()
    names = ("y1", "z1", "y2", "z2", "theta1", "theta2", "theta3")
    q = np.stack([cols[n] for n in names], -1)
    qd = np.stack([cols[f"{n}_dot"] for n in names], -1)
    U = control_vector(np.stack([cols[f"u{i}"] for i in range(1, 5)], -1))
    qdd = forward_dynamics(q, qd, U, P)
    th, w = q[:, 4:7], qd[:, 4:7]
    l1, l2, l3 = P.l1, P.l2, P.l3
    h = np.stack([-0.5 * l1 * np.sin(th[:, 0]) * w[:, 0] ** 2 + 0.5 * l2 * np.sin(th[:, 1]) * w[:, 1] ** 2
                  - l3 * np.sin(th[:, 2]) * w[:, 2] ** 2,
                  0.5 * l1 * np.cos(th[:, 0]) * w[:, 0] ** 2 + 0.5 * l2 * np.cos(th[:, 1]) * w[:, 1] ** 2
                  + l3 * np.cos(th[:, 2]) * w[:, 2] ** 2], -1)  # fmt: skip
    p_ddot = np.einsum("nij,nj->ni", payload_jacobian(q, P), qdd) + h
    f = -0.5 * P.m3 * (p_ddot + np.array([0.0, P.g]))
    c = np.stack([np.stack([np.sin(th[:, 0]), -np.cos(th[:, 0])], -1),
                  np.stack([-np.sin(th[:, 1]), -np.cos(th[:, 1])], -1)], 1)  # fmt: skip
    expected = np.einsum("nj,nij->ni", f, c)
    got = cable_tensions(cols["t"], q, qd, P)
    inner = slice(2, -2)  # the one-sided differences at the ends are first order
    assert np.max(np.abs(got[inner] - expected[inner])) < 0.01 * P.m3 * P.g / 2
    assert np.ptp(expected) > 0.5, "the run must load the cables unevenly for the comparison to say anything"


# --- the animation of a real simulate run --------------------------------------------------------------------


def test_mavlift_plot_writes_a_gif_with_the_asked_frames_and_the_tensions(sim_run: Path) -> None:
    r = run_cli("plot", str(sim_run), "--frames", "12", "--fps", "5")
    assert r.returncode == 0, r.stderr
    gif = sim_run / "animation.gif"
    for name in ("animation.gif", "animation_frame.png", "tensions.png", "positions.png"):
        assert str(sim_run / name) in r.stdout, name
    with Image.open(gif) as im:
        assert im.format == "GIF"
        assert im.n_frames == 12
        assert im.info["duration"] == 200  # 5 fps
    with Image.open(sim_run / "animation_frame.png") as im:
        assert im.format == "PNG"


def test_the_models_cables_end_where_the_logged_angles_put_them(sim_run: Path) -> None:
    from mavlift.viz.animation import SceneFigure

    (scene,) = folder_scenes(sim_run)
    cols, _ = read_csv(sim_run / "pd.csv")
    sf = SceneFigure([scene], max_frames=6)
    try:
        k = 3
        sf.draw(k)
        row = int(sf.rows[0][k])
        y1, z1, y2, z2 = (cols[n][row] for n in ("y1", "z1", "y2", "z2"))
        th1, th2 = cols["theta1"][row], cols["theta2"][row]
        ends = [(y1 + 8.0 * math.sin(th1), z1 - 8.0 * math.cos(th1)),
                (y2 - 8.0 * math.sin(th2), z2 - 8.0 * math.cos(th2))]  # fmt: skip
        panel = sf.panels[0]
        for j, (top, end) in enumerate(zip([(y1, z1), (y2, z2)], ends, strict=True)):
            xy = panel.cables[j].get_xydata()
            np.testing.assert_allclose(xy[0], top, atol=1e-12)
            np.testing.assert_allclose(xy[-1], end, atol=1e-12)
        np.testing.assert_allclose(panel.payload.get_xydata(), ends, atol=1e-12)
        # the rotor bars at the model's attitude: perpendicular to thrust (-sin phi1, cos phi1), (sin phi2, cos phi2)
        phi1, phi2 = cols["phi1"][row], cols["phi2"][row]
        for bar, thrust in zip(panel.rotors, [(-math.sin(phi1), math.cos(phi1)), (math.sin(phi2), math.cos(phi2))],
                               strict=True):  # fmt: skip
            d = np.diff(bar.get_xydata(), axis=0)[0]
            assert abs(d @ thrust) < 1e-12 and np.linalg.norm(d) == pytest.approx(2.0 / 2)  # l0 / 2
        assert abs(phi1) > 1e-4, "the frame must show a tilt for the check to say anything"
        assert f"t = {cols['t'][row]:6.2f} s" in sf.clock.get_text()
        assert sf.panels[0].ax.get_aspect() == 1.0
    finally:
        sf.close()


def test_a_folder_without_the_geometry_still_plots_and_says_why_in_one_line(sim_run: Path, tmp_path: Path) -> None:
    old = tmp_path / "old"
    shutil.copytree(sim_run, old)
    (old / "summary.json").unlink()
    for stale in old.glob("animation*"):
        stale.unlink()
    r = run_cli("plot", str(old))
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("\n") == 1 and "no animation" in r.stderr and "summary.json" in r.stderr
    assert (old / "positions.png").is_file() and not (old / "animation.gif").exists()


@pytest.mark.parametrize("args", [("--fps", "0"), ("--fps", "ten"), ("--frames", "1")])
def test_a_bad_fps_or_frame_count_is_one_line_exit_2(sim_run: Path, args: tuple[str, str],
                                                     capsys: pytest.CaptureFixture[str]) -> None:  # fmt: skip
    from mavlift.cli import main

    with pytest.raises(SystemExit) as exit_:  # argparse's error path, as `mavlift plot ... --fps 0` takes it
        main(["plot", str(sim_run), *args])
    err = capsys.readouterr().err
    assert exit_.value.code == 2
    assert err.count("\n") == 1 and args[0] in err and "Traceback" not in err


def _has_ffmpeg() -> bool:
    import importlib.util

    return shutil.which("ffmpeg") is not None or importlib.util.find_spec("imageio_ffmpeg") is not None


@pytest.mark.skipif(_has_ffmpeg(), reason="an ffmpeg is installed (PATH or imageio-ffmpeg): mp4 can be written")
def test_mp4_without_ffmpeg_is_one_line_exit_2(sim_run: Path, tmp_path: Path) -> None:
    r = run_cli("plot", str(sim_run), "--animation-format", "mp4", "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "ffmpeg" in r.stderr
    assert not (tmp_path / "o").exists(), "nothing is drawn before the format is known to work"


@pytest.mark.skipif(not _has_ffmpeg(), reason="no ffmpeg on PATH and no imageio-ffmpeg: MP4 cannot be written here")
def test_mp4_through_ffmpeg_has_the_asked_frames(sim_run: Path, tmp_path: Path) -> None:
    out = tmp_path / "mp4"
    r = run_cli("plot", str(sim_run), "--out", str(out), "--animation-format", "mp4", "--frames", "8", "--fps", "4")
    assert r.returncode == 0, r.stderr
    data = (out / "animation.mp4").read_bytes()
    assert data[4:8] == b"ftyp"
    from mavlift.viz.animation import mp4_available

    assert mp4_available()
    import matplotlib

    probe = subprocess.run([matplotlib.rcParams["animation.ffmpeg_path"], "-i", str(out / "animation.mp4"), "-map",
                            "0:v:0", "-c", "copy", "-f", "null", "-"], capture_output=True, text=True,
                           timeout=60)  # fmt: skip
    frames = re.findall(r"frame=\s*(\d+)", probe.stderr)
    assert frames and int(frames[-1]) == 8, probe.stderr[-500:]


# --- a synthetic 3-D plant truth log -------------------------------------------------------------------------

TRUTH_COLUMNS = (
    ["t_s"]
    + [f"uav{i}_{k}" for i in range(2)
       for k in ("e", "n", "u", "qw", "qx", "qy", "qz", "m0", "m1", "m2", "m3", "armed")]
    + ["payload_e", "payload_n", "payload_u", "cable1_len", "cable2_len", "cable1_tension_n", "cable2_tension_n",
       "th1", "th2", "th3", "th1_dot", "th2_dot", "th3_dot", "slack1", "slack2",
       "hook1_n", "hook1_u", "hook2_n", "hook2_u", "end1_n", "end1_u", "end2_n", "end2_u"]
)  # fmt: skip
L = 1.0  # cable length [m]
PITCH = math.radians(20.0)  # vehicle 0's nose up
N_ROWS = 40


def test_the_synthetic_log_has_the_plants_columns() -> None:
    pytest.importorskip("mujoco")
    from sim_plant.px4_sim.server import TRUTH_COLUMNS as PLANT

    assert list(PLANT) == TRUTH_COLUMNS
    assert set(_TRUTH_NEEDS) <= set(PLANT)


def synthetic_truth(folder: Path) -> list[dict[str, float]]:
    """Vehicles at North 0 and 1.2 m, 2 m up, hooks 0.05 m below; cables 1 m from the hooks to payload ends at North
    0.2 and 1.0 m. Rows 0-19 both cables taut (2.45 N); rows 20-39 the payload 0.3 m higher: cable 2 slack."""
    folder.mkdir()
    # Vehicle 0 pitched nose-up about East: body forward (North, Up) = (cos, sin); nose North at rest.
    R = np.array([[0.0, -1.0, 0.0], [math.cos(PITCH), 0.0, -math.sin(PITCH)], [math.sin(PITCH), 0.0, math.cos(PITCH)]])
    q0 = dcm_to_quaternion(R)
    q_north = dcm_to_quaternion(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    rows = []
    drop = math.sqrt(L**2 - 0.2**2)
    for r in range(N_ROWS):
        lifted = 0.3 if r >= 20 else 0.0
        end1 = (0.2, 1.95 - drop)
        end2 = (1.0, 1.95 - drop + lifted)
        row = {c: 0.0 for c in TRUTH_COLUMNS}
        row.update(t_s=10.0 + 0.02 * r, uav0_n=0.0, uav0_u=2.0, uav1_n=1.2, uav1_u=2.0, uav0_armed=1.0, uav1_armed=1.0,
                   hook1_n=0.0, hook1_u=1.95, hook2_n=1.2, hook2_u=1.95, end1_n=end1[0], end1_u=end1[1],
                   end2_n=end2[0], end2_u=end2[1], payload_n=0.6, payload_u=end1[1] - 0.05,
                   cable1_len=math.dist((0.0, 1.95), end1), cable2_len=math.dist((1.2, 1.95), end2),
                   cable1_tension_n=2.45, cable2_tension_n=0.0 if lifted else 2.45)  # fmt: skip
        for k, v in zip("wxyz", q0, strict=True):
            row[f"uav0_q{k}"] = float(v)
        for k, v in zip("wxyz", q_north, strict=True):
            row[f"uav1_q{k}"] = float(v)
        rows.append({c: float(f"{v:.6g}") for c, v in row.items()})  # as written
    with (folder / "plant_truth.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRUTH_COLUMNS)
        for row in rows:
            w.writerow([f"{row[c]:.6g}" for c in TRUTH_COLUMNS])
    (folder / "summary.json").write_text(json.dumps({"config": {"params": {
        "m1": 1.5, "m2": 1.5, "m3": 0.5, "l0": 0.8, "l1": L, "l2": L, "l3": 0.05, "g": 9.80665}}}))  # fmt: skip
    return rows


def test_a_truth_log_draws_taut_cables_straight_to_the_logged_ends_and_slack_ones_sagging(tmp_path: Path) -> None:
    from mavlift.viz.animation import CABLE_STYLE, SceneFigure

    rows = synthetic_truth(tmp_path / "plant")
    (scene,) = folder_scenes(tmp_path / "plant")
    sf = SceneFigure([scene], max_frames=N_ROWS)
    try:
        panel = sf.panels[0]
        for r in (5, 30):  # both taut; cable 2 slack
            sf.draw(r)
            assert int(sf.rows[0][r]) == r
            logged = rows[r]
            for j, c in enumerate(panel.cables, start=1):
                xy = c.get_xydata()
                np.testing.assert_allclose(xy[0], (logged[f"hook{j}_n"], logged[f"hook{j}_u"]), atol=1e-6)
                np.testing.assert_allclose(xy[-1], (logged[f"end{j}_n"], logged[f"end{j}_u"]), atol=1e-6)
            np.testing.assert_allclose(
                panel.payload.get_xydata(),
                [(logged["end1_n"], logged["end1_u"]), (logged["end2_n"], logged["end2_u"])],
                atol=1e-6,
            )
            taut, slack = panel.cables[0], panel.cables[1]
            assert len(taut.get_xydata()) == 2 and taut.get_linestyle() == "-"
            if r == 5:
                assert len(slack.get_xydata()) == 2 and slack.get_linestyle() == "-"
            else:  # drawn dashed, hanging below its chord, as long as the cable
                xy = slack.get_xydata()
                assert slack.get_linestyle() == "--" and slack.get_color() == CABLE_STYLE["slack"]["color"]
                assert len(xy) > 2 and xy[len(xy) // 2, 1] < 0.5 * (xy[0, 1] + xy[-1, 1]) - 0.05
                assert np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)) == pytest.approx(L, rel=1e-3)
            # vehicle 0's rotor bar is pitched 20 degrees nose-up, vehicle 1's level
            bar0, bar1 = (b.get_xydata() for b in panel.rotors)
            np.testing.assert_allclose(
                bar0[1] - bar0[0], 2 * ROTOR_HALF_M * np.array([math.cos(PITCH), math.sin(PITCH)]), atol=1e-5
            )
            np.testing.assert_allclose(bar1[1] - bar1[0], [2 * ROTOR_HALF_M, 0.0], atol=1e-5)
        assert "phase: armed, cable slack" in sf.clock.get_text()
    finally:
        sf.close()


def test_mavlift_plot_animates_a_truth_log_alone(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from mavlift.cli import main

    synthetic_truth(tmp_path / "plant")
    assert main(["plot", str(tmp_path / "plant"), "--frames", "7"]) == 0
    assert str(tmp_path / "plant" / "animation.gif") in capsys.readouterr().out
    with Image.open(tmp_path / "plant" / "animation.gif") as im:
        assert im.format == "GIF" and im.n_frames == 7
        # Regression: 331 x 532 px with 7-point text, too small to read. Still small in bytes.
        assert im.size[0] >= 800, im.size
    assert (tmp_path / "plant" / "animation.gif").stat().st_size < 400_000
    assert (tmp_path / "plant" / "tensions.png").is_file()


def test_every_text_of_the_animation_is_at_least_10_points() -> None:
    from matplotlib.text import Text

    from mavlift.viz.animation import SceneFigure
    from mavlift.viz.animdata import truth_scene

    n = 50
    cols = {c: np.zeros(n) for c in TRUTH_COLUMNS}
    cols.update(t_s=np.arange(n) * 0.02, uav0_u=np.full(n, 2.0), uav1_n=np.full(n, 1.0), uav1_u=np.full(n, 2.0),
                hook1_u=np.full(n, 2.0), hook2_n=np.full(n, 1.0), hook2_u=np.full(n, 2.0), end2_n=np.full(n, 1.0),
                end1_u=np.full(n, 1.0), end2_u=np.full(n, 1.0), payload_n=np.full(n, 0.5), payload_u=np.full(n, 0.9),
                cable1_len=np.ones(n), cable2_len=np.ones(n))  # fmt: skip
    sf = SceneFigure([truth_scene(cols, (1.0, 1.0))], max_frames=3)
    try:
        sf.draw(1)
        sf.fig.canvas.draw()
        texts = [t for t in sf.fig.findobj(Text) if t.get_text().strip()]
        assert len(texts) > 10  # title, clock, axis labels, ticks, legend, tensions
        small = [(t.get_text(), t.get_fontsize()) for t in texts if t.get_fontsize() < 10]
        assert not small, small
        assert sf.fig.get_size_inches()[0] * sf.fig.dpi >= 800
    finally:
        sf.close()


# --- pure selections -----------------------------------------------------------------------------------------


def test_frames_are_capped_evenly_spaced_and_include_both_ends(sim_run: Path) -> None:
    (scene,) = folder_scenes(sim_run)
    rows = frame_rows(scene, 9)
    assert len(rows) == 9 and rows[0] == 0 and rows[-1] == len(scene.t_s) - 1
    np.testing.assert_allclose(np.diff(scene.t_s[rows]), scene.t_s[-1] / 8, atol=0.021)  # a 0.02 s log


def test_a_state_without_the_angles_is_no_animation() -> None:
    with pytest.raises(NoAnimationDataError, match="theta1"):
        model_scene({"t": np.arange(3.0), **{c: np.zeros(3) for c in ("y1", "z1", "y2", "z2")}}, P, "x")


def test_the_models_cable_ends_are_l_below_a_hanging_uav() -> None:
    ends = cable_ends(np.array([2.0, 10.0, 4.0, 10.0, 0.0, 0.0, 0.0]), P)
    np.testing.assert_allclose(ends, [[2.0, 2.0], [4.0, 2.0]])


def test_a_model_cable_that_would_push_is_drawn_apart_from_a_taut_one() -> None:
    """Pulled down at 2 g, the payload would have to be pushed: T = -m3 g / 2, drawn as the link pushing."""
    from mavlift.viz.animation import CABLE_STYLE, SceneFigure, cable_state

    t = np.linspace(0.0, 1.0, 21)
    cols = {"t": t, **{f"{n}_dot": np.zeros_like(t) for n in ("y1", "y2", "theta1", "theta2", "theta3")}}
    cols.update(y1=np.full_like(t, 2.0), y2=np.full_like(t, 4.0), theta1=np.zeros_like(t), theta2=np.zeros_like(t),
                theta3=np.zeros_like(t), z1=10.0 - P.g * t**2, z2=10.0 - P.g * t**2, z1_dot=-2 * P.g * t,
                z2_dot=-2 * P.g * t)  # fmt: skip
    scene = model_scene(cols, P, "down")
    assert scene.tension_n is not None
    np.testing.assert_allclose(scene.tension_n, -P.m3 * P.g / 2, rtol=1e-9)
    assert cable_state(scene, 5, 0) == "pushing"
    sf = SceneFigure([scene], max_frames=3)
    try:
        sf.draw(1)
        line = sf.panels[0].cables[0]
        assert line.get_linestyle() == ":" and line.get_color() == CABLE_STYLE["pushing"]["color"]
        assert len(line.get_xydata()) == 2  # a rigid link: still straight
    finally:
        sf.close()


def test_a_mission_flown_without_a_swing_sensor_or_plant_truth_is_no_animation(tmp_path: Path) -> None:
    """PX4 SIH carries no payload: control.csv's angles are not measured, so no payload is drawn from them."""
    folder = tmp_path / "sih"
    folder.mkdir()
    (folder / "control.csv").write_text("t,y1,z1,phase\n0,0,0,fly\n0.01,0,0,fly\n")
    params = {"m1": 1.5, "m2": 1.5, "m3": 0.5, "l0": 1.0, "l1": 1.0, "l2": 1.0, "l3": 0.05}
    (folder / "summary.json").write_text(json.dumps({"config": {"params": params, "mission": {"swing": "disabled"}}}))
    with pytest.raises(NoAnimationDataError, match="swing was not measured"):
        folder_scenes(folder)


def test_a_cable_out_of_the_plane_is_judged_taut_by_its_3d_length_and_drawn_with_its_plane_length() -> None:
    """A payload swung East: cable 1 taut at 1 m in 3-D shows 0.8 m in the plane, still taut; cable 2, slack with
    0.6 m of its 1 m out of the plane, is drawn 0.8 m long (regression: the plane's chord once read as slack)."""
    from mavlift.viz.animdata import cable_polyline, truth_scene

    cols = {c: np.zeros(2) for c in TRUTH_COLUMNS}
    cols.update(t_s=np.array([0.0, 0.02]), hook1_u=np.full(2, 2.0), end1_u=np.full(2, 1.2),  # 0.8 m in the plane
                hook2_n=np.full(2, 1.0), hook2_u=np.full(2, 2.0), end2_n=np.full(2, 1.0), end2_u=np.full(2, 1.5),
                cable1_len=np.full(2, 1.0), cable2_len=np.full(2, math.hypot(0.5, 0.6)))  # fmt: skip
    scene = truth_scene(cols, (1.0, 1.0))
    assert scene.taut[0].tolist() == [True, False]
    assert scene.rotor_axis is not None and np.isnan(scene.rotor_axis).all()  # all-zero quaternions: no bars
    assert scene.plane_length_m[0, 1] == pytest.approx(0.8)
    drawn = cable_polyline(scene.hook[0, 1], scene.end[0, 1], float(scene.plane_length_m[0, 1]), taut=False)
    assert np.sum(np.linalg.norm(np.diff(drawn, axis=0), axis=1)) == pytest.approx(0.8, rel=1e-3)
