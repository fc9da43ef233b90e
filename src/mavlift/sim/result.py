"""One results type for every run, and why the run ended."""

from __future__ import annotations

import csv
import enum
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavlift.model.params import Q_NAMES, FloatArray


class ExitStatus(enum.Enum):
    """Why an offline run ended."""

    COMPLETE = 0
    NAN_STATE = 1
    ANGLE_LIMIT = 2  # an angle reached +-90 deg: Assumption 1 no longer holds


#: Column names of the CSV (SI units, radians); the first eight are the contract of ``mavlift simulate``.
CSV_COLUMNS: tuple[str, ...] = (
    "t",
    *Q_NAMES,
    *(f"{n}_dot" for n in Q_NAMES),
    "u1", "u2", "u3", "u4", "f1", "f2", "phi1", "phi2", "clip_flags", "a1", "a2", "V",
)  # fmt: skip


@dataclass(frozen=True, eq=False)
class Result:
    """Time series of one closed-loop run.

    Shapes: ``t`` (n,) [s]; ``q``, ``q_dot`` (n, 7) [m, rad, m/s, rad/s]; ``u`` (n, 4) the law's output
    [N]; ``f`` (n, 2) thrust [N] and ``phi`` (n, 2) attitude [rad] after limits; ``clip`` (n,) Remark-1
    clipping bits; ``a`` (n, 2) Remark-1 denominators [N]; ``V`` (n,) storage function (10) [J].
    """

    scenario: str
    law: str
    t: FloatArray
    q: FloatArray
    q_dot: FloatArray
    u: FloatArray
    f: FloatArray
    phi: FloatArray
    clip: np.ndarray
    a: FloatArray
    V: FloatArray
    status: ExitStatus

    def table(self) -> FloatArray:
        """All columns of ``CSV_COLUMNS`` as one (n, len(CSV_COLUMNS)) array."""
        return np.column_stack(
            [self.t, self.q, self.q_dot, self.u, self.f, self.phi, self.clip.astype(float), self.a, self.V]
        )

    def write_csv(self, path: Path) -> None:
        with path.open("w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(CSV_COLUMNS)
            for row in self.table():
                w.writerow([f"{v:.9g}" for v in row])
