"""Pictures of a 3-D plant run from its ground truth (``plant_truth.csv`` in a run folder of
``mavlift mission run configs/px4_payload.toml --px4-sitl ...``): an animation of the two vehicles, the cables and
the payload in the North-Up plane (GIF through matplotlib's Pillow writer), one frame of it as PNG, and the cable
tensions and swing angles over time.

Usage: python scripts/plot_plant3d.py RUN_DIR [--fps 10] [--frames 150]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("--fps", type=int, default=10)
    ap.add_argument("--frames", type=int, default=150, help="at most this many animation frames (default 150)")
    args = ap.parse_args()
    run = Path(args.run_dir)
    path = run / "plant_truth.csv"
    if not path.is_file():
        print(f"plot_plant3d: {path}: no such file (a 3-D plant run folder holds it)", file=sys.stderr)
        return 2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    t = np.genfromtxt(path, delimiter=",", names=True)
    ts = t["t_s"] - t["t_s"][0]

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a1.plot(ts, t["cable1_tension_n"], label="cable 1")
    a1.plot(ts, t["cable2_tension_n"], label="cable 2")
    a1.set_ylabel("tension [N]")
    a1.set_ylim(0, max(10.0, 1.2 * float(np.percentile(t["cable1_tension_n"], 99.5))))
    a1.legend()
    for k in ("th1", "th2", "th3"):
        a2.plot(ts, np.degrees(t[k]), label=k)
    a2.set_ylabel("swing [deg] (plumb while a cable is slack)")
    a2.set_xlabel("t [s]")
    a2.legend()
    fig.tight_layout()
    fig.savefig(run / "plant_tensions.png", dpi=110)
    plt.close(fig)

    # the flight only (from the first motor command to the last), evenly sampled
    on = np.flatnonzero((t["uav0_m0"] > 0) | (t["uav1_m0"] > 0))
    lo, hi = (int(on[0]), int(on[-1]) + 1) if len(on) else (0, len(ts))
    rows = np.linspace(lo, hi - 1, min(args.frames, hi - lo)).astype(int)
    fig, ax = plt.subplots(figsize=(6, 4.5), dpi=70)
    ys = np.concatenate([t["uav0_n"], t["uav1_n"], t["payload_n"]])
    zs = np.concatenate([t["uav0_u"], t["uav1_u"], t["payload_u"]])
    ax.set_xlim(ys.min() - 0.8, ys.max() + 0.8)
    ax.set_ylim(-0.1, zs.max() + 0.6)
    ax.set_aspect("equal")
    ax.set_xlabel("North = paper Y [m]")
    ax.set_ylabel("Up = paper Z [m]")
    ax.axhline(0.0, color="0.4", lw=1)
    (uavs,) = ax.plot([], [], "s", color="tab:blue", ms=12)
    (c1,) = ax.plot([], [], "-", color="0.2")
    (c2,) = ax.plot([], [], "-", color="0.2")
    (load,) = ax.plot([], [], "-", color="tab:orange", lw=5)
    title = ax.set_title("")

    def frame(i: int) -> tuple:
        r = rows[i]
        uavs.set_data([t["uav0_n"][r], t["uav1_n"][r]], [t["uav0_u"][r], t["uav1_u"][r]])
        c1.set_data([t["hook1_n"][r], t["end1_n"][r]], [t["hook1_u"][r], t["end1_u"][r]])  # straight even if slack
        c2.set_data([t["hook2_n"][r], t["end2_n"][r]], [t["hook2_u"][r], t["end2_u"][r]])
        load.set_data([t["end1_n"][r], t["end2_n"][r]], [t["end1_u"][r], t["end2_u"][r]])
        title.set_text(f"t = {ts[r]:5.1f} s   T = {t['cable1_tension_n'][r]:4.1f} / {t['cable2_tension_n'][r]:4.1f} N")
        return uavs, c1, c2, load, title

    anim = FuncAnimation(fig, frame, frames=len(rows), blit=False)
    anim.save(run / "plant3d.gif", writer=PillowWriter(fps=args.fps))
    frame(int(np.argmax(t["payload_u"][rows])))
    fig.savefig(run / "plant3d_frame.png", dpi=110)
    plt.close(fig)
    print(f"wrote {run / 'plant3d.gif'}, {run / 'plant3d_frame.png'}, {run / 'plant_tensions.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
