"""The animation of a run (two vehicles, two cables, the payload in the paper's plane), one still frame of it, and
the cable tensions over time (draws only: what is drawn comes from ``mavlift.viz.animdata``).

GIF through matplotlib's Pillow writer (Pillow comes with matplotlib); MP4 through its ffmpeg writer, only where
an ``ffmpeg`` is on PATH or the imageio-ffmpeg wheel is installed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np

from mavlift.errors import UsageError
from mavlift.viz.animdata import (
    Scene,
    active_span,
    cable_polyline,
    describe_tensions,
    describe_time,
    folder_scenes,
    frame_rows,
    hanging_tension_n,
    plot_limits,
    rows_at,
    run_params,
    showcase_row,
)

AnimationFormat = Literal["gif", "mp4"]
FORMATS: tuple[str, ...] = ("gif", "mp4")
#: Defaults of ``mavlift plot``: 80 frames at 10 fps, a few seconds of drawing for a normal run.
DEFAULT_FPS = 10
DEFAULT_FRAMES = 80
#: What each cable state looks like.
CABLE_STYLE: dict[str, dict[str, Any]] = {
    "taut": {"color": "0.15", "linestyle": "-", "linewidth": 1.3},
    "slack": {"color": "0.55", "linestyle": "--", "linewidth": 1.1},
    "pushing": {"color": "tab:red", "linestyle": ":", "linewidth": 1.6},  # the 7-DOF model's rigid link pushes
}
#: The animation's size: WIDTH_IN inches at DPI (800 px wide for one scene), text at FONT_PT and more; it was 331 px
#: wide with 7-point text, too small to read.
WIDTH_IN = 8.0
DPI = 100
FONT_PT = 10
_UAV_COLOUR = "tab:blue"
_LOAD_COLOUR = "tab:orange"


def _pyplot():  # type: ignore[no-untyped-def]
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def mp4_available() -> bool:
    """Whether matplotlib finds an ffmpeg to write MP4: on PATH (its ``animation.ffmpeg_path``), else the binary
    the imageio-ffmpeg wheel carries, where that is installed (then matplotlib is pointed at it)."""
    import matplotlib
    from matplotlib.animation import FFMpegWriter

    if FFMpegWriter.isAvailable():
        return True
    try:
        import imageio_ffmpeg  # optional: a wheel with an ffmpeg inside, for machines without one
    except ImportError:
        return False
    matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
    return bool(FFMpegWriter.isAvailable())


def check_format(fmt: str) -> None:
    """UsageError (one line) for a format that cannot be written here."""
    if fmt not in FORMATS:
        raise UsageError(f"--animation-format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    if fmt == "mp4" and not mp4_available():
        raise UsageError(
            "--animation-format mp4 needs ffmpeg on PATH or the imageio-ffmpeg wheel (neither found); use gif"
        )


def cable_state(scene: Scene, row: int, j: int) -> str:
    """How cable j is drawn at ``row``: taut, slack, or pushing (a rigid model cable with negative tension)."""
    if not scene.taut[row, j]:
        return "slack"
    if scene.tension_n is not None and scene.kind == "model" and scene.tension_n[row, j] < 0:
        return "pushing"
    return "taut"


class ScenePanel:
    """The artists of one scene on one axes; ``draw(row)`` puts them at one sample."""

    def __init__(self, ax: Any, scene: Scene, limits: tuple[tuple[float, float], tuple[float, float]]) -> None:
        from matplotlib.lines import Line2D

        self.ax, self.scene = ax, scene
        (y0, y1), (z0, z1) = limits
        ax.set_xlim(y0, y1)
        ax.set_ylim(z0, z1)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlabel(scene.y_label, fontsize=FONT_PT)
        ax.set_ylabel(scene.z_label, fontsize=FONT_PT)
        ax.tick_params(labelsize=FONT_PT)
        ax.grid(alpha=0.25)
        ax.axhline(scene.ground_z_m, color="0.35", linewidth=1.2)
        self.rotors = [ax.plot([], [], "-", color=_UAV_COLOUR, linewidth=3, solid_capstyle="round")[0]
                       for _ in range(2)]  # fmt: skip
        self.uavs = ax.plot([], [], "s", color=_UAV_COLOUR, markersize=6)[0]
        self.cables = [ax.plot([], [], **CABLE_STYLE["taut"])[0] for _ in range(2)]
        self.body = ax.fill([], [], color=_LOAD_COLOUR, alpha=0.35, linewidth=0)[0]  # the payload's box
        self.payload = ax.plot([], [], "-", color=_LOAD_COLOUR, linewidth=4, solid_capstyle="butt")[0]  # its top
        self.centre = ax.plot([], [], "o", color="saddlebrown", markersize=3)[0]
        ax.set_title(scene.label, fontsize=FONT_PT + 1)
        self.info = ax.text(0.98, 0.02, "", transform=ax.transAxes, ha="right", va="bottom", fontsize=FONT_PT)
        states = ("taut", "slack") if scene.kind == "plant3d" else ("taut", "pushing")
        names = {"taut": "taut cable", "slack": "slack cable", "pushing": "model link pushing (T < 0)"}
        bar = " and rotor bar" if scene.kind == "plant3d" else " and rotor bar (attitude φ)"
        self.handles = [Line2D([], [], marker="s", color=_UAV_COLOUR, linestyle="-", label="UAV" +
                               (bar if scene.rotor_axis is not None else "")),
                        *(Line2D([], [], label=names[s], **CABLE_STYLE[s]) for s in states),
                        Line2D([], [], color=_LOAD_COLOUR, linewidth=4, label="payload (top; centre: dot)"),
                        Line2D([], [], color="0.35", label=scene.ground_label)]  # fmt: skip

    def draw(self, row: int) -> list[Any]:
        sc = self.scene
        self.uavs.set_data(sc.uav[row, :, 0], sc.uav[row, :, 1])
        for i, bar in enumerate(self.rotors):
            if sc.rotor_axis is None or not np.isfinite(sc.rotor_axis[row, i]).all():
                bar.set_data([], [])
            else:
                a = sc.rotor_axis[row, i] * sc.rotor_half_m
                c = sc.uav[row, i]
                bar.set_data([c[0] - a[0], c[0] + a[0]], [c[1] - a[1], c[1] + a[1]])
        for j, line in enumerate(self.cables):
            state = cable_state(sc, row, j)
            pts = cable_polyline(sc.hook[row, j], sc.end[row, j], float(sc.plane_length_m[row, j]), state != "slack")
            line.set_data(pts[:, 0], pts[:, 1])
            line.set(**CABLE_STYLE[state])
        e = sc.end[row]
        self.payload.set_data(e[:, 0], e[:, 1])
        # The box hangs below its attachments: its far side lies twice the centre's offset from their midpoint.
        down = 2.0 * (sc.payload[row] - e.mean(axis=0))
        self.body.set_xy(np.array([e[0], e[1], e[1] + down, e[0] + down]))
        self.centre.set_data([sc.payload[row, 0]], [sc.payload[row, 1]])
        self.info.set_text(describe_tensions(sc, row))
        return [self.body, *self.rotors, self.uavs, *self.cables, self.payload, self.centre, self.info]


class SceneFigure:
    """One figure with a panel per scene (the laws of a simulation side by side), all at the same time."""

    def __init__(self, scenes: Sequence[Scene], max_frames: int, dpi: int = DPI) -> None:
        plt = _pyplot()
        self.scenes = list(scenes)
        self.times = scenes[0].t_s[frame_rows(scenes[0], max_frames)]
        self.rows = [rows_at(sc, self.times) for sc in self.scenes]
        limits = plot_limits(self.scenes, self.rows)
        n = len(self.scenes)
        ncols = min(n, 2)
        nrows = math.ceil(n / ncols)
        (y0, y1), (z0, z1) = limits
        aspect = (z1 - z0) / max(y1 - y0, 1e-6)
        w = WIDTH_IN if n == 1 else WIDTH_IN / 2 + 0.4
        h = min(max(w * aspect, 3.5), 7.0) + 2.0  # the plane, then the title and the legend below it
        self.fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows), dpi=dpi, squeeze=False,
                                      layout="constrained")  # fmt: skip
        for ax in axes.ravel()[n:]:
            ax.set_visible(False)
        self.panels = [ScenePanel(ax, sc, limits) for ax, sc in zip(axes.ravel(), self.scenes, strict=False)]
        # The clock in the figure's title: one line for every panel (a text per panel per frame was most of a
        # frame's drawing time).
        self.clock = self.fig.suptitle(f"{self.scenes[0].source}\n ", fontsize=FONT_PT + 1)
        self.fig.legend(handles=self.panels[0].handles, loc="outside lower center", ncols=2, fontsize=FONT_PT,
                        frameon=False)  # fmt: skip

    def __len__(self) -> int:
        return len(self.times)

    def draw(self, k: int) -> list[Any]:
        """Frame k: every panel at the k-th frame time."""
        self.clock.set_text(f"{self.scenes[0].source}\n{describe_time(self.scenes[0], int(self.rows[0][k]))}")
        return [self.clock, *(a for p, rows in zip(self.panels, self.rows, strict=True) for a in p.draw(int(rows[k])))]

    def close(self) -> None:
        _pyplot().close(self.fig)


def _blit_writer(fmt: AnimationFormat, fps: int) -> Any:
    """matplotlib's Pillow (GIF) or ffmpeg (MP4) writer, taking each frame from the canvas as drawn (blitted)
    instead of redrawing the whole figure per frame: the axes, ticks and legend are drawn once (a full redraw per
    frame cost ~0.1 s)."""
    from matplotlib.animation import FFMpegWriter, PillowWriter
    from PIL import Image

    class BlitPillowWriter(PillowWriter):
        palette: Any = None

        def grab_frame(self, **savefig_kwargs: Any) -> None:
            buf = self.fig.canvas.buffer_rgba()
            im = Image.frombuffer("RGBA", self.frame_size, bytes(buf), "raw", "RGBA", 0, 1).convert("RGB")
            # One palette for every frame, from the first (its legend shows every colour drawn): quantising each
            # frame on its own took 20 ms a frame, most of the animation's time.
            if self.palette is None:
                self.palette = im.quantize(colors=64)
            self._frames.append(im.quantize(palette=self.palette, dither=Image.Dither.NONE))

    class BlitFFMpegWriter(FFMpegWriter):
        def grab_frame(self, **savefig_kwargs: Any) -> None:
            self._proc.stdin.write(bytes(self.fig.canvas.buffer_rgba()))  # frame_format "rgba", as setup() told ffmpeg

    return BlitPillowWriter(fps=fps) if fmt == "gif" else BlitFFMpegWriter(fps=fps)


def write_animation(scenes: Sequence[Scene], path: Path, fps: int = DEFAULT_FPS, max_frames: int = DEFAULT_FRAMES,
                    fmt: AnimationFormat = "gif") -> Path:  # fmt: skip
    """The animation as GIF (Pillow) or MP4 (ffmpeg) at ``path``: at most ``max_frames`` frames. The still parts are
    drawn once; each frame redraws only the moving artists on top of them."""
    check_format(fmt)
    sf = SceneFigure(scenes, max_frames)
    try:
        canvas = sf.fig.canvas
        writer = _blit_writer(fmt, fps)
        with writer.saving(sf.fig, str(path), dpi=sf.fig.dpi):  # first: ffmpeg's writer may round the figure's size
            for a in sf.draw(0):
                a.set_animated(True)
            canvas.draw()
            background = canvas.copy_from_bbox(sf.fig.bbox)
            for k in range(len(sf)):
                canvas.restore_region(background)
                for a in sf.draw(k):
                    sf.fig.draw_artist(a)
                writer.grab_frame()
    finally:
        sf.close()
    return path


def write_frame(scenes: Sequence[Scene], path: Path, max_frames: int = DEFAULT_FRAMES, dpi: int = DPI) -> Path:
    """One still of the animation (``animdata.showcase_row`` of the first scene) as PNG."""
    sf = SceneFigure(scenes, max_frames, dpi=dpi)
    try:
        showcase = showcase_row(scenes[0], frame_rows(scenes[0], max_frames))
        k = int(np.argmin(np.abs(sf.times - scenes[0].t_s[showcase])))
        sf.draw(k)
        sf.fig.savefig(path, dpi=dpi)
    finally:
        sf.close()
    return path


def plot_tensions(scenes: Sequence[Scene], path: Path, hanging_n: float | None = None) -> Path | None:
    """Cable tensions over time (a panel per cable, scenes overlaid; slack stretches shaded) and, for the 3-D truth,
    its swing angles. ``hanging_n``: the model's hanging tension, dashed. None if no scene has tensions."""
    with_t = [sc for sc in scenes if sc.tension_n is not None]
    if not with_t:
        return None
    plt = _pyplot()
    swing = [sc for sc in with_t if sc.kind == "plant3d" and sc.theta_rad is not None]
    n = 2 + (1 if swing else 0)
    fig, axes = plt.subplots(n, 1, figsize=(8, 2.3 * n + 0.4), sharex=True, squeeze=False)
    ax = axes[:, 0]
    phase_patches: list[Any] = []
    for j in range(2):
        top, bottom = 0.0, 0.0
        for sc in with_t:
            assert sc.tension_n is not None
            finite = sc.tension_n[:, j][np.isfinite(sc.tension_n[:, j])]
            peak = f" (peak {finite.max():.1f} N)" if finite.size else ""
            label = (sc.label if len(with_t) > 1 else f"cable {j + 1}") + peak
            ax[j].plot(sc.t_s, sc.tension_n[:, j], linewidth=1.0, label=label)
            if finite.size:
                top = max(top, float(np.percentile(finite, 99.5)))
                bottom = min(bottom, float(np.percentile(finite, 0.5)))
            if not sc.taut[:, j].all():
                ax[j].fill_between(sc.t_s, 0, 1, where=~sc.taut[:, j], color="0.6", alpha=0.25, linewidth=0,
                                   transform=ax[j].get_xaxis_transform(), label="slack")  # fmt: skip
        if len(with_t) == 1 and with_t[0].kind == "model" and with_t[0].phase is not None:  # a mission's phases
            from matplotlib.patches import Patch

            from mavlift.viz.plotdata import phase_spans
            from mavlift.viz.plots import PHASE_COLOURS

            spans = phase_spans(with_t[0].t_s, with_t[0].phase)
            for span in spans:
                ax[j].axvspan(span.t0_s, span.t1_s, color=PHASE_COLOURS.get(span.phase, "#eeeeee"), alpha=0.3, lw=0)
            phase_patches = [Patch(color=PHASE_COLOURS.get(ph, "#eeeeee"), alpha=0.5, label=f"phase: {ph}")
                             for ph in dict.fromkeys(sp.phase for sp in spans)]  # fmt: skip
        if hanging_n is not None:
            ax[j].axhline(
                hanging_n, color="k", linestyle="--", linewidth=0.8, label=f"hanging m3 g/2 = {hanging_n:.3g}"
            )
        ax[j].axhline(0.0, color="0.4", linewidth=0.6)
        # A snap load (the plant's at lift-off, the model's plastic touchdown) would flatten the rest: the axis
        # holds 99 % of the samples, the label gives the peak.
        top = max(top, hanging_n or 0.0, 1.0) * 1.3
        ax[j].set_ylim(bottom - 0.05 * (top - bottom), top)
        ax[j].set_ylabel(f"cable {j + 1} tension [N]")
        ax[j].grid(alpha=0.3)
        ax[j].legend(handles=ax[j].get_legend_handles_labels()[0] + phase_patches, loc="best", fontsize=7)
    if swing:
        sc = swing[0]
        assert sc.theta_rad is not None
        for k in range(3):
            ax[2].plot(sc.t_s, np.degrees(sc.theta_rad[:, k]), linewidth=1.0, label=f"θ{k + 1}")
        ax[2].set_ylabel("swing [deg]\n(both cables taut)", fontsize=8)
        ax[2].grid(alpha=0.3)
        ax[2].legend(loc="best", fontsize=7)
    ax[-1].set_xlabel(with_t[0].time_label)
    if len(with_t) == 1 and with_t[0].kind == "plant3d":  # the flight, not the plant's wait on the ground for EKF2
        lo, hi = active_span(with_t[0])
        ax[-1].set_xlim(float(with_t[0].t_s[lo]), float(with_t[0].t_s[hi - 1]))
    note = ("the model's rigid cables: T = -(m3/2)(p'' + g e_z) . c_i (docs/model.md); negative: the link pushes"
            if with_t[0].kind == "model" else "the plant's cable constraint forces")  # fmt: skip
    fig.suptitle(f"Cable tensions — {with_t[0].source}\n{note}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def animate_folder(folder: Path, out_dir: Path | None = None, *, animation: bool = True, fps: int = DEFAULT_FPS,
                   max_frames: int = DEFAULT_FRAMES, fmt: AnimationFormat = "gif") -> list[Path]:  # fmt: skip
    """A run folder's tension figure (``tensions.png``) and, unless ``animation`` is False, its animation
    (``animation.gif``/``.mp4``) and one frame (``animation_frame.png``); NoAnimationDataError (one line) if the
    folder has no trajectory to draw."""
    scenes = folder_scenes(folder)
    out = out_dir if out_dir is not None else folder
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    params = run_params(folder)
    hanging = hanging_tension_n(params) if params is not None and scenes[0].kind == "model" else None
    tensions = plot_tensions(scenes, out / "tensions.png", hanging)
    if tensions is not None:
        written.append(tensions)
    if animation:
        written.append(write_animation(scenes, out / f"animation.{fmt}", fps, max_frames, fmt))
        written.append(write_frame(scenes, out / "animation_frame.png", max_frames))
    return written
