"""Physical parameters and state of the two-UAV, one-payload system (paper §2, Fig. 1).

Plane YOZ: Y horizontal, Z up, gravity along -Z. Angles th1, th2 are the cables' angles from +Z and th3
the payload's tilt, with cable 2 measured the mirrored way round (paper eq. (1) and the appendix).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from mavlift.errors import FieldError
from mavlift.layout import Layout

FloatArray = NDArray[np.float64]

#: Index of each generalised coordinate in q = [y1 z1 y2 z2 th1 th2 th3] (paper eq. (1)).
Q_NAMES: tuple[str, ...] = ("y1", "z1", "y2", "z2", "theta1", "theta2", "theta3")
#: The state vector x = [q, q_dot] (14,), named from ``Q_NAMES``: ``STATE.Y1``, ``STATE.THETA1_DOT``, ...
STATE = Layout("x", ("Q", tuple(n.upper() for n in Q_NAMES)), ("Q_DOT", tuple(f"{n.upper()}_DOT" for n in Q_NAMES)))
N_Q = STATE.Q_END
N_X = STATE.SIZE
#: ``PlantParams.as_array``: the plant as the compiled model takes it.
PARAMS = Layout("params", ("M1", 1), ("M2", 1), ("M3", 1), ("L1", 1), ("L2", 1), ("L3", 1), ("G", 1), ("EPS", 1))
#: ``PlantParams.nominal_array``: what a controller uses of a plant (Remark 1, the lateral hold): masses, g.
NOMINAL = Layout("nominal", ("M", ("M1", "M2", "M3")), ("G", 1))


def _require_positive(owner: str, name: str, value: float) -> None:
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise FieldError(owner, name, f"must be a number, got {value!r}")
    if not math.isfinite(value) or value <= 0.0:
        raise FieldError(owner, name, f"must be a positive finite number, got {value!r}")


@dataclass(frozen=True)
class PlantParams:
    """Masses [kg], lengths [m], gravity [m/s^2] of paper §2, plus the regularisation of the model.

    Attributes
    ----------
    m1, m2 : UAV masses [kg].
    m3 : payload mass [kg].
    l0 : distance between the cables' payload ends [m]; it never enters the dynamics, only the targets.
    l1, l2 : cable lengths [m].
    l3 : half the payload's thickness [m].
    g : gravitational acceleration [m/s^2] (the paper prints "9.8 kg m/s^2"; read m/s^2).
    eps : angle-inertia regularisation (dimensionless, > 0). The printed M_c is singular; the well-posed
        model adds ``eps * diag(m_c55, m_c66, m_c77)`` to the angle block (docs/model.md).
    """

    m1: float
    m2: float
    m3: float
    l0: float
    l1: float
    l2: float
    l3: float
    g: float = 9.8
    eps: float = 1e-2

    def __post_init__(self) -> None:
        for name in ("m1", "m2", "m3", "l0", "l1", "l2", "l3", "g", "eps"):
            _require_positive("params", name, getattr(self, name))

    def as_array(self) -> FloatArray:
        """Pack as float64 ``PARAMS`` (m1, m2, m3, l1, l2, l3, g, eps) for the compiled kernels."""
        return PARAMS.pack(M1=self.m1, M2=self.m2, M3=self.m3, L1=self.l1, L2=self.l2, L3=self.l3, G=self.g,
                           EPS=self.eps)  # fmt: skip

    def nominal_array(self) -> FloatArray:
        """Pack as float64 ``NOMINAL`` (m1, m2, m3, g): the controller's view of this plant."""
        return NOMINAL.pack(M=(self.m1, self.m2, self.m3), G=self.g)

    @property
    def hover_thrust_n(self) -> tuple[float, float]:
        """Thrust [N] each UAV needs at rest: its own weight plus half the payload's (paper's u2, u4)."""
        return ((self.m1 + self.m3 / 2) * self.g, (self.m2 + self.m3 / 2) * self.g)


@dataclass(frozen=True)
class State:
    """Generalised coordinates q = [y1 z1 y2 z2 th1 th2 th3] ([m], [rad]) and their rates q_dot."""

    q: FloatArray
    q_dot: FloatArray = field(default_factory=lambda: np.zeros(N_Q))

    def __post_init__(self) -> None:
        q = np.asarray(self.q, dtype=np.float64).reshape(-1)
        q_dot = np.asarray(self.q_dot, dtype=np.float64).reshape(-1)
        if q.shape != (N_Q,) or q_dot.shape != (N_Q,):
            raise ValueError(f"state: q and q_dot must have {N_Q} entries, got {q.shape} and {q_dot.shape}")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(q_dot))):
            raise ValueError("state: q and q_dot must be finite")
        q.flags.writeable = False
        q_dot.flags.writeable = False
        object.__setattr__(self, "q", q)
        object.__setattr__(self, "q_dot", q_dot)

    @classmethod
    def from_x(cls, x: FloatArray) -> State:
        """From the stacked state vector x = [q, q_dot] (14,)."""
        x = np.asarray(x, dtype=np.float64)
        return cls(q=x[:N_Q], q_dot=x[N_Q:])

    @property
    def x(self) -> FloatArray:
        """The stacked state vector [q, q_dot] (14,)."""
        return np.concatenate([self.q, self.q_dot])

    @property
    def xi1(self) -> FloatArray:
        """UAV 1 position (y1, z1) [m]."""
        return self.q[0:2]

    @property
    def xi2(self) -> FloatArray:
        """UAV 2 position (y2, z2) [m]."""
        return self.q[2:4]

    @property
    def theta(self) -> FloatArray:
        """Cable and payload angles (th1, th2, th3) [rad]."""
        return self.q[4:7]

    @property
    def theta_dot(self) -> FloatArray:
        """Angle rates [rad/s]."""
        return self.q_dot[4:7]
