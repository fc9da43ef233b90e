"""External disturbances of a scenario (paper §4, group 3), in a form the compiled integrator reads.

The paper applies "a 5 degree pulse disturbance on th1 and th2 from 30 s to 30.5 s and from 60 s to 60.5 s"
without saying how it enters the model. Two readings are offered (docs/model.md says which the paper
configs use and why):

* ``angle_kick``: at ``start_s`` the listed angles jump by ``amplitude_deg`` (velocities unchanged);
* ``angle_torque``: a rectangular generalised force on the angle equations over [start_s, end_s), sized
  so that its value on angle i equals the gravity torque that would hold that angle at ``amplitude_deg``
  ((m3 g l1/2) sin a for th1, (m3 g l2/2) sin a for th2, m3 g l3 sin a for th3);
* ``force``: a rectangular generalised force [N] on the UAV coordinates (y1, z1, y2, z2), e.g. wind.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavlift.errors import FieldError
from mavlift.model.params import FloatArray, PlantParams

KIND_FORCE = 0  # generalised force on q over [t0, t1)
KIND_KICK = 1  # state jump on q at t0

DIST_KINDS = ("angle_kick", "angle_torque", "force")
#: One packed row: [kind, t0, t1, value on q1..q7].
DIST_COLS = 10


@dataclass(frozen=True)
class Disturbance:
    """One disturbance event. ``values`` has 3 entries (th1..th3) for the angle kinds, 4 for ``force``."""

    kind: str
    start_s: float
    end_s: float
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.kind not in DIST_KINDS:
            raise FieldError("disturbance", "kind", f"must be one of {', '.join(DIST_KINDS)}, got {self.kind!r}")
        if not (math.isfinite(self.start_s) and self.start_s >= 0):
            raise FieldError("disturbance", "start_s", f"must be a non-negative number, got {self.start_s!r}")
        if not (math.isfinite(self.end_s) and self.end_s >= self.start_s):
            raise FieldError("disturbance", "end_s", f"must be >= start_s, got {self.end_s!r}")
        n = 4 if self.kind == "force" else 3
        vals = tuple(float(v) for v in self.values)
        if len(vals) != n or not all(math.isfinite(v) for v in vals):
            name = "force_n" if self.kind == "force" else "amplitude_deg"
            raise FieldError("disturbance", name, f"must be {n} finite numbers, got {self.values!r}")
        object.__setattr__(self, "values", vals)

    def packed(self, p: PlantParams) -> FloatArray:
        """The packed row the integrator reads, in the units of the state (rad) or of U (N, N m)."""
        row = np.zeros(DIST_COLS)
        row[1] = self.start_s
        row[2] = self.end_s
        if self.kind == "force":
            row[0] = KIND_FORCE
            row[3:7] = self.values
        elif self.kind == "angle_kick":
            row[0] = KIND_KICK
            row[7:10] = np.radians(self.values)
        else:
            row[0] = KIND_FORCE
            s = np.sin(np.radians(self.values))
            row[7:10] = p.m3 * p.g * np.array([p.l1 / 2, p.l2 / 2, p.l3]) * s
        return row


def pack_disturbances(items: tuple[Disturbance, ...], p: PlantParams) -> FloatArray:
    """(n, DIST_COLS) array; one inert row when there are none, so kernels always get a 2-D array."""
    if not items:
        row = np.zeros((1, DIST_COLS))
        row[0, 1] = row[0, 2] = np.inf
        return row
    return np.stack([d.packed(p) for d in items])
