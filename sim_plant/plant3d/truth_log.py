"""The 3-D plant's ground-truth log, ``plant_truth.csv``: one row per 20 ms of plant time, the same columns whoever
steps the world (PX4's external simulator ``sim_plant.px4_sim`` or the bundled emulator), so one plotting path
(``mavlift plot``, ``scripts/plot_plant3d.py``) reads both.

Columns: time [s]; per vehicle its centre ENU [m], attitude quaternion (MuJoCo's, ENU <- FLU, [w, x, y, z]), motor
commands 0..1 and armed flag; the payload's centre ENU; cable lengths [m] and tensions [N]; the swing angles and
rates in the North-Up plane (``World3d.swing``, ungated) [rad, rad/s]; slack events per cable; the hooks' and the
payload attachments' (North, Up) [m] for pictures of the plane.
"""

from __future__ import annotations

from pathlib import Path
from typing import TextIO

from sim_plant.plant3d.world import World3d

TRUTH_COLUMNS = (
    ["t_s"]
    + [f"uav{i}_{k}" for i in range(2)
       for k in ("e", "n", "u", "qw", "qx", "qy", "qz", "m0", "m1", "m2", "m3", "armed")]
    + ["payload_e", "payload_n", "payload_u", "cable1_len", "cable2_len", "cable1_tension_n", "cable2_tension_n",
       "th1", "th2", "th3", "th1_dot", "th2_dot", "th3_dot", "slack1", "slack2",
       "hook1_n", "hook1_u", "hook2_n", "hook2_u", "end1_n", "end1_u", "end2_n", "end2_u"]
)  # fmt: skip

#: The log's period [s] (50 Hz).
TRUTH_PERIOD_S = 0.02


def truth_row(w: World3d, armed: tuple[bool, bool] | list[bool]) -> list[float]:
    """One row of ``TRUTH_COLUMNS`` from the world's current state and each vehicle's armed flag."""
    row: list[float] = [w.time_s]
    for i in range(2):
        b = w.data.xpos[w._uav[i]]
        q = w.data.xquat[w._uav[i]]
        row += [*b, *q, *w.motor_cmd[i], float(armed[i])]
    sw = w.swing()
    row += [*w.payload_pos_enu_m(), w.cable_length_m(0), w.cable_length_m(1), w.cable_tension_n(0),
            w.cable_tension_n(1), *sw.theta_rad, *sw.theta_dot_rad_s, *w.slack_events]  # fmt: skip
    for site in (*w._hook, *w._end):  # ENU: North (index 1) and Up (index 2)
        row += [float(w.data.site_xpos[site][1]), float(w.data.site_xpos[site][2])]
    return row


def format_row(row: list[float]) -> str:
    return ",".join(f"{v:.6g}" for v in row) + "\n"


class TruthLog:
    """``plant_truth.csv`` being written: the header at once, then whole lines (line-buffered, so a killed plant
    leaves whole lines only)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._fh: TextIO | None = open(path, "w", encoding="utf-8", buffering=1)  # noqa: SIM115 (closed by close())
        self._fh.write(",".join(TRUTH_COLUMNS) + "\n")
        self.rows = 0

    def write(self, w: World3d, armed: tuple[bool, bool] | list[bool]) -> None:
        if self._fh is not None:
            self._fh.write(format_row(truth_row(w, armed)))
            self.rows += 1

    def close(self) -> None:
        if self._fh is not None:
            self._fh.close()
            self._fh = None
