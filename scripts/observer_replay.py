"""The swing observer replayed on a flown run's flight.tlog, against its plant_truth.csv (docs/results/observer.md).

What the bridge's observer saw, message by message: each vehicle's HIGHRES_IMU, ATTITUDE_QUATERNION,
LOCAL_POSITION_NED (and HIGHRES_IMU's barometric altitude) and EXTENDED_SYS_STATE, and the thrust the bridge sent
(SET_ATTITUDE_TARGET, through the config's thrust map) while both vehicles were in OFFBOARD. One observer update per
HIGHRES_IMU of vehicle 1, as in the bridge; the ground reference while both report on the ground. ``--set
KEY=VALUE`` changes an ``ObserverParams`` field (e.g. ``bias_rate_std_m=0.05``), to see what a tuning would have
given on the same data. Prints the RMS and max error over the samples airborne with both cables taut where the
observer was valid.

Usage: python scripts/observer_replay.py RUN_DIR [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from dataclasses import fields
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from mavlift.config import load_mission, load_scenario
from mavlift.errors import MavliftError
from mavlift.estimation import ObserverParams, SwingObserver, VehicleSample
from mavlift.frames import PlaneMapping
from mavlift.offboard.telemetry import HIGHRES_IMU_PRESSURE_ALT

OFFBOARD_MAIN_MODE = 6  # PX4's custom_mode main mode (bits 16-23)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    run = a.run_dir
    for name in ("flight.tlog", "plant_truth.csv", "scenario.toml"):
        if not (run / name).is_file():
            print(f"observer_replay: {run / name}: no such file", file=sys.stderr)
            return 2
    scenario = load_scenario(run / "scenario.toml")
    names = {f.name for f in fields(ObserverParams)}
    kw: dict[str, float] = {}
    for item in a.set:
        key, _, value = item.partition("=")
        if key not in names or not value:
            print(f"observer_replay: --set {item}: not KEY=VALUE of an ObserverParams field", file=sys.stderr)
            return 2
        kw[key] = float(value)
    params = ObserverParams.from_plant(scenario.params, **kw)
    q0 = scenario.start.q
    maps = (PlaneMapping(origin_y_m=float(q0[0]), origin_z_m=float(q0[1])),
            PlaneMapping(origin_y_m=float(q0[2]), origin_z_m=float(q0[3])))  # fmt: skip
    try:
        max_n = load_mission(run / "scenario.toml").vehicles[0].thrust_map.max_thrust_n
    except MavliftError as exc:
        print(f"observer_replay: {exc}", file=sys.stderr)
        return 2
    obs = SwingObserver(params, maps)
    cache: dict[int, dict[str, object]] = {1: {}, 2: {}}
    thrust = {1: 0.0, 2: 0.0}
    out = []
    log = mavutil.mavlink_connection(str(run / "flight.tlog"))
    while (m := log.recv_match()) is not None:
        t, sys_id = m.get_type(), m.get_srcSystem()
        if t == "SET_ATTITUDE_TARGET":
            thrust[m.target_system] = m.thrust * max_n
            continue
        if sys_id not in cache or m.get_srcComponent() != 1:
            continue
        c = cache[sys_id]
        if t == "HEARTBEAT":
            c["offboard"] = (m.custom_mode >> 16) & 0xFF == OFFBOARD_MAIN_MODE
        elif t == "EXTENDED_SYS_STATE":
            c["landed"] = m.landed_state == 1
        elif t == "ATTITUDE_QUATERNION":
            c["q"] = (m.q1, m.q2, m.q3, m.q4)
        elif t == "LOCAL_POSITION_NED":
            c["lp"] = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
        elif t == "HIGHRES_IMU":
            c["imu"] = (m.xacc, m.yacc, m.zacc)
            if m.fields_updated & HIGHRES_IMU_PRESSURE_ALT:
                c["baro"] = m.pressure_alt
            if sys_id != 1 or not all(k in cache[i] for i in (1, 2) for k in ("q", "lp", "imu")):
                continue
            s = [VehicleSample(cache[i]["q"], cache[i]["imu"], cache[i]["lp"][:3], cache[i]["lp"][3:], thrust[i],
                                 cache[i].get("baro"))  # type: ignore[index, arg-type]
                 for i in (1, 2)]  # fmt: skip
            if all(cache[i].get("landed") for i in (1, 2)):
                obs.reference_on_ground(s[0], s[1], (float(q0[2] - q0[0]), float(q0[3] - q0[1])))
            if not all(cache[i].get("offboard") for i in (1, 2)):
                continue
            e = obs.update(m.time_usec / 1e6, s[0], s[1])
            out.append((m.time_usec / 1e6, cache[1]["lp"][0], e.valid, *e.theta_rad))  # type: ignore[index]
    with (run / "plant_truth.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    tr = {k: np.array([float(r[k]) for r in rows]) for k in ("t_s", "uav0_n", "payload_u", "cable1_tension_n",
                                                             "cable2_tension_n", "th1", "th2", "th3")}  # fmt: skip
    est = np.array(out)
    north = est[:, 1] + maps[0].origin_y_m

    def err(off: float) -> float:
        return float(np.mean((np.interp(est[:, 0] + off, tr["t_s"], tr["uav0_n"]) - north) ** 2))

    span = float(tr["t_s"][-1])
    grid = np.arange(-span - est[-1, 0], span, 0.02)
    off = float(grid[int(np.argmin([err(o) for o in grid]))])
    fine = np.arange(off - 0.03, off + 0.03, 0.001)
    off = float(fine[int(np.argmin([err(o) for o in fine]))])
    tt = est[:, 0] + off
    taut = (np.interp(tt, tr["t_s"], tr["cable1_tension_n"]) > 0.5) & (
        np.interp(tt, tr["t_s"], tr["cable2_tension_n"]) > 0.5
    )
    mask = taut & (np.interp(tt, tr["t_s"], tr["payload_u"]) > 0.3) & (est[:, 2] > 0.5)
    n = int(mask.sum())
    print(f"params: {kw or 'defaults'}; clock offset {off:+.3f} s; {n} of {len(tt)} updates valid, airborne, taut")
    for k in range(3):
        e = np.degrees(est[:, 3 + k] - np.interp(tt, tr["t_s"], tr[f"th{k + 1}"]))[mask]
        print(f"  th{k + 1}: RMS {math.sqrt(float(np.mean(e**2))):.2f} deg, max {float(np.abs(e).max()):.1f} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
