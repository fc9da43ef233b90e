"""Gains of every law as frozen, validated values (paper §3.1, §4)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavlift.errors import FieldError
from mavlift.model.params import FloatArray


def _vector(owner: str, name: str, values: Sequence[float], n: int, *, positive: bool) -> tuple[float, ...]:
    if isinstance(values, str | bytes) or not isinstance(values, Sequence | np.ndarray):
        raise FieldError(owner, name, f"must be a list of {n} numbers, got {values!r}")
    vals = list(values)
    if len(vals) != n:
        raise FieldError(owner, name, f"must have {n} entries, got {len(vals)}")
    out = []
    for i, v in enumerate(vals):
        if isinstance(v, bool) or not isinstance(v, int | float | np.floating | np.integer):
            raise FieldError(owner, f"{name}[{i}]", f"must be a number, got {v!r}")
        fv = float(v)
        if not math.isfinite(fv) or (fv <= 0.0 if positive else fv < 0.0):
            need = "positive" if positive else "non-negative"
            raise FieldError(owner, f"{name}[{i}]", f"must be a {need} finite number, got {v!r}")
        out.append(fv)
    return tuple(out)


def _scalar(owner: str, name: str, value: float) -> float:
    return _vector(owner, name, [value], 1, positive=True)[0]


@dataclass(frozen=True)
class EnergyGains:
    """Gains of the improved law (13)-(14); the basic law (12) uses only ``k_p`` and ``k_d``.

    All are positive (paper: K_p, K_d, K in R+^{4x4} diagonal; k_y, k_y1, k_y2, k_z, k_z1, k_z2 in R+).
    ``k_p`` [N], ``k_d`` [N], ``k`` [N] multiply atan terms; ``k_y*k_y1`` etc. are forces [N] too.
    """

    k_p: tuple[float, float, float, float]
    k_d: tuple[float, float, float, float]
    k: tuple[float, float, float, float]
    k_y: float
    k_y1: float
    k_y2: float
    k_z: float
    k_z1: float
    k_z2: float

    def __post_init__(self) -> None:
        for name in ("k_p", "k_d", "k"):
            object.__setattr__(self, name, _vector("gains.energy", name, getattr(self, name), 4, positive=True))
        for name in ("k_y", "k_y1", "k_y2", "k_z", "k_z1", "k_z2"):
            object.__setattr__(self, name, _scalar("gains.energy", name, getattr(self, name)))


@dataclass(frozen=True)
class PDGains:
    """The PD baseline u_i = -k_pi e_i - k_di e_i_dot (paper §4): ``k_p`` [N/m], ``k_d`` [N s/m]."""

    k_p: tuple[float, float, float, float]
    k_d: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        for name in ("k_p", "k_d"):
            object.__setattr__(self, name, _vector("gains.pd", name, getattr(self, name), 4, positive=True))


@dataclass(frozen=True)
class LQRWeights:
    """LQR weights of paper §4 for the per-UAV reduced state [e_y, e_y_dot, e_z, e_z_dot, th, th_dot]."""

    Q: tuple[float, float, float, float, float, float]
    R: tuple[float, float]

    def __post_init__(self) -> None:
        object.__setattr__(self, "Q", _vector("gains.lqr", "Q", self.Q, 6, positive=False))
        object.__setattr__(self, "R", _vector("gains.lqr", "R", self.R, 2, positive=True))


@dataclass(frozen=True)
class LQRGains:
    """State feedback per UAV: ``k_uav[i]`` is 2x6 (rows: u_y, u_z; the paper's k1, k2 transposed).

    Columns follow the reduced state [e_y, e_y_dot, e_z, e_z_dot, th, th_dot], with th the cable angle in
    UAV 1's convention (th1 for UAV 1, -th2 for UAV 2, see docs/model.md).
    """

    k_uav1: FloatArray
    k_uav2: FloatArray

    def __post_init__(self) -> None:
        for name in ("k_uav1", "k_uav2"):
            k = np.array(getattr(self, name), dtype=np.float64)
            if k.shape != (2, 6) or not np.all(np.isfinite(k)):
                raise FieldError("gains.lqr", name, f"must be a finite 2x6 matrix, got shape {k.shape}")
            k.flags.writeable = False
            object.__setattr__(self, name, k)
