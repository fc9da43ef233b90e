"""Packed vectors laid out from one named table (``mavlift.layout``): offsets, packing, and the vectors the
kernels really read and write."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mavlift.config import load_mission
from mavlift.control.remarks import LIMITS, ActuatorLimits
from mavlift.frames import MAP_ROW, PlaneMapping
from mavlift.layout import Layout
from mavlift.model.params import NOMINAL, PARAMS, STATE, PlantParams
from mavlift.offboard.step import OUT, SNAPSHOT, plan_step, snapshot_vector, step_vector

ROOT = Path(__file__).resolve().parents[1]


def test_offsets_follow_the_table_in_order() -> None:
    lay = Layout("t", ("A", 3), ("B", ("B1", "B2")), ("C", 1))
    got = (lay.A, lay.A_END, lay.B, lay.B1, lay.B2, lay.B_END, lay.C, lay.C_END, lay.SIZE)
    assert got == (0, 3, 3, 3, 4, 5, 5, 6, 6)
    assert list(lay.fields()) == [("A", 0, 3), ("B", 3, 2), ("C", 5, 1)]
    with pytest.raises(AttributeError, match="no field 'D'"):
        _ = lay.D
    with pytest.raises(AttributeError, match="read-only"):
        lay.A = 1  # type: ignore[misc]


def test_a_name_given_twice_is_refused() -> None:
    with pytest.raises(ValueError, match="'X' named twice"):
        Layout("t", ("X", 2), ("Y", ("X",)))
    with pytest.raises(ValueError, match="no elements"):
        Layout("t", ("X", ()))


def test_pack_fills_every_element_once_by_name() -> None:
    np.testing.assert_array_equal(LIMITS.pack(F_MIN=1.0, F_MAX=(2.0, 3.0), TILT_MAX=0.5), [1.0, 2.0, 3.0, 0.5])
    np.testing.assert_array_equal(LIMITS.pack(F_MIN=1.0, F_MAX1=2.0, F_MAX2=3.0, TILT_MAX=0.5), [1.0, 2.0, 3.0, 0.5])
    with pytest.raises(ValueError, match="missing TILT_MAX"):
        LIMITS.pack(F_MIN=1.0, F_MAX=(2.0, 3.0))
    with pytest.raises(ValueError, match="F_MAX takes 2 numbers"):
        LIMITS.pack(F_MIN=1.0, F_MAX=2.0, TILT_MAX=0.5)
    with pytest.raises(ValueError, match="F_MAX1 given twice"):
        LIMITS.pack(F_MIN=1.0, F_MAX=(2.0, 3.0), F_MAX1=2.0, TILT_MAX=0.5)
    with pytest.raises(ValueError, match="no field 'F_MAX_END'"):
        LIMITS.pack(F_MIN=1.0, F_MAX_END=(2.0, 3.0), TILT_MAX=0.5)


def test_the_packed_parameter_vectors_carry_each_value_where_its_name_says() -> None:
    p = PlantParams(m1=1.0, m2=2.0, m3=3.0, l0=4.0, l1=5.0, l2=6.0, l3=7.0, g=8.0, eps=0.5)
    a = p.as_array()
    assert (a[PARAMS.M1], a[PARAMS.M3], a[PARAMS.L1], a[PARAMS.L3], a[PARAMS.G], a[PARAMS.EPS]) == (1, 3, 5, 7, 8, 0.5)
    n = p.nominal_array()
    assert (n[NOMINAL.M1], n[NOMINAL.M2], n[NOMINAL.M3], n[NOMINAL.G]) == (1.0, 2.0, 3.0, 8.0)
    lim = ActuatorLimits(f_max_n=(100.0, 120.0), tilt_max_rad=0.4, f_min_n=5.0).as_array()
    assert (lim[LIMITS.F_MIN], lim[LIMITS.F_MAX2], lim[LIMITS.TILT_MAX]) == (5.0, 120.0, 0.4)
    row = PlaneMapping(y_axis="east", origin_y_m=1.5, origin_z_m=-2.0, yaw_rad=0.3).kernel_row
    assert (row[MAP_ROW.YN], row[MAP_ROW.YE], row[MAP_ROW.LN], row[MAP_ROW.LE]) == (0.0, 1.0, -1.0, 0.0)
    assert (row[MAP_ROW.ORIGIN_Y], row[MAP_ROW.ORIGIN_Z], row[MAP_ROW.YAW]) == (1.5, -2.0, 0.3)
    assert STATE.THETA3 == 6 and STATE.Y1_DOT == 7 and STATE.SIZE == 14


def test_the_step_output_is_where_its_layout_says() -> None:
    cfg = load_mission(ROOT / "configs" / "paper_group1.toml")
    s = cfg.scenario
    maps = (cfg.vehicles[0].mapping, cfg.vehicles[1].mapping)
    tmaps = (cfg.vehicles[0].thrust_map, cfg.vehicles[1].thrust_map)
    plan = plan_step(maps, s.law("pd"), s.target, s.controller_params, s.limits, tmaps)
    # UAV 1 0.5 m north of its origin (paper +Y = North), swinging; UAV 2 at its origin.
    snap = snapshot_vector([0.5, 0.0, 0.0], [0.1, 0.0, -0.2], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
                           [0.01, 0.02, 0.03], [0.0, 0.0, 0.0])  # fmt: skip
    assert snap[SNAPSHOT.N1] == 0.5 and snap[SNAPSHOT.VD1] == -0.2 and snap[SNAPSHOT.THETA + 2] == 0.03
    v = step_vector(plan, snap)
    assert v.shape == (OUT.SIZE,)
    x = v[OUT.X : OUT.X_END]
    assert x[STATE.Y1] == pytest.approx(s.start.q[0] + 0.5) and x[STATE.Z1_DOT] == pytest.approx(0.2)
    assert x[STATE.THETA2] == 0.02
    kp, kd = s.gains.pd.k_p, s.gains.pd.k_d
    assert v[OUT.U1] == pytest.approx(-kp[0] * (x[STATE.Y1] - s.target.y1d) - kd[0] * x[STATE.Y1_DOT])
    u1, u2 = v[OUT.U1], v[OUT.U2]
    a1 = u2 + (s.controller_params.m1 + s.controller_params.m3 / 2) * s.controller_params.g
    assert v[OUT.A1] == pytest.approx(a1) and v[OUT.F1] == pytest.approx(math.hypot(u1, a1))
    assert v[OUT.PHI1] == pytest.approx(math.atan2(-u1, a1)) and v[OUT.FLAGS] == 0.0
    assert np.linalg.norm(v[OUT.Q1 : OUT.Q1_END]) == pytest.approx(1.0)
    assert v[OUT.THR1] == pytest.approx(v[OUT.F_SENT1] / tmaps[0].max_thrust_n)
