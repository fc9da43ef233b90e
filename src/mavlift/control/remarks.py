"""Remark 1 (force command -> thrust and attitude) and Remark 2 (gain bound against singular attitude)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavlift.control.gains import EnergyGains
from mavlift.control.kernels import CLIP_F1, CLIP_F2, CLIP_TILT1, CLIP_TILT2, remark1_kernel
from mavlift.errors import FieldError
from mavlift.layout import Layout
from mavlift.model.params import FloatArray, PlantParams

#: ``ActuatorLimits.as_array``: Remark 1's limits as the compiled kernels take them, thrust [N], tilt [rad].
LIMITS = Layout("limits", ("F_MIN", 1), ("F_MAX", ("F_MAX1", "F_MAX2")), ("TILT_MAX", 1))


@dataclass(frozen=True)
class ActuatorLimits:
    """Per-vehicle limits applied after Remark 1: thrust [N] and tilt [rad] from the vertical."""

    f_max_n: tuple[float, float]
    tilt_max_rad: float
    f_min_n: float = 0.0

    def __post_init__(self) -> None:
        f = tuple(float(v) for v in self.f_max_n)
        if len(f) != 2 or not all(math.isfinite(v) and v > 0 for v in f):
            raise FieldError("limits", "f_max_n", f"must be two positive numbers, got {self.f_max_n!r}")
        object.__setattr__(self, "f_max_n", f)
        if not (math.isfinite(self.tilt_max_rad) and 0.0 < self.tilt_max_rad < math.pi / 2):
            deg = math.degrees(self.tilt_max_rad)
            raise FieldError("limits", "tilt_max_deg", f"must be in (0, 90) degrees, got {deg!r}")
        if not (math.isfinite(self.f_min_n) and 0.0 <= self.f_min_n < min(f)):
            raise FieldError("limits", "f_min_n", f"must be in [0, f_max), got {self.f_min_n!r}")

    def as_array(self) -> FloatArray:
        """Pack as float64 ``LIMITS`` (f_min, f_max1, f_max2, tilt_max)."""
        return LIMITS.pack(F_MIN=self.f_min_n, F_MAX=self.f_max_n, TILT_MAX=self.tilt_max_rad)


@dataclass(frozen=True)
class ForceCommand:
    """u_t = [u1 u2 u3 u4] [N]: the thrusts' Y and Z components minus (m_i + m3/2) g (eq. (1))."""

    u1: float
    u2: float
    u3: float
    u4: float

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.u1, self.u2, self.u3, self.u4)


@dataclass(frozen=True)
class ThrustAttitude:
    """Remark 1's output after limits: thrust magnitudes [N], desired attitudes [rad], what was clipped.

    ``a1_n``, ``a2_n`` are the vertical thrust components u2 + (m1 + m3/2) g and u4 + (m2 + m3/2) g before
    clipping: the denominators of Remark 1's atan2, which Remark 2 is meant to keep positive.
    """

    f1_n: float
    f2_n: float
    phi1_rad: float
    phi2_rad: float
    clipped_f1: bool
    clipped_f2: bool
    clipped_tilt1: bool
    clipped_tilt2: bool
    a1_n: float
    a2_n: float

    @property
    def clipped(self) -> bool:
        return self.clipped_f1 or self.clipped_f2 or self.clipped_tilt1 or self.clipped_tilt2

    @classmethod
    def from_kernel(cls, f1: float, f2: float, phi1: float, phi2: float, flags: float, a1: float,
                    a2: float) -> ThrustAttitude:  # fmt: skip
        """From ``remark1_kernel``'s tuple (f1, f2, phi1, phi2, clip flags, a1, a2)."""
        b = int(flags)
        return cls(f1_n=f1, f2_n=f2, phi1_rad=phi1, phi2_rad=phi2, clipped_f1=bool(b & CLIP_F1),
                   clipped_f2=bool(b & CLIP_F2), clipped_tilt1=bool(b & CLIP_TILT1), clipped_tilt2=bool(b & CLIP_TILT2),
                   a1_n=a1, a2_n=a2)  # fmt: skip


def remark1(u: ForceCommand, p: PlantParams, limits: ActuatorLimits) -> ThrustAttitude:
    """Remark 1 with limits: f_i = |(u, u + (m_i + m3/2) g)|, phi1d = atan2(-u1, ...), phi2d = atan2(u3, ...)."""
    return ThrustAttitude.from_kernel(*remark1_kernel(
        u.u1, u.u2, u.u3, u.u4, p.m1, p.m2, p.m3, p.g,
        limits.f_min_n, limits.f_max_n[0], limits.f_max_n[1], limits.tilt_max_rad,
    ))  # fmt: skip


@dataclass(frozen=True)
class Remark2Check:
    """Remark 2 per vehicle: the gain sums against the bounds (2 m_i + m3) g / pi [N]; margin = bound - sum."""

    sums_n: tuple[float, float]
    bounds_n: tuple[float, float]

    @property
    def margins_n(self) -> tuple[float, float]:
        return (self.bounds_n[0] - self.sums_n[0], self.bounds_n[1] - self.sums_n[1])

    @property
    def satisfied(self) -> bool:
        return all(m > 0 for m in self.margins_n)

    def describe(self) -> str:
        parts = [
            f"UAV {i + 1}: {s:.1f} vs bound {b:.1f} N (margin {b - s:+.1f})"
            for i, (s, b) in enumerate(zip(self.sums_n, self.bounds_n, strict=True))
        ]
        return "; ".join(parts)


def remark2(gains: EnergyGains, p: PlantParams, *, basic: bool = False) -> Remark2Check:
    """Remark 2: k_p2 + k_d2 + k_2 + k_z k_z1 < (2 m1 + m3) g / pi, and with index 4, k_z2 and m2.

    With the bound, |u2| < (m1 + m3/2) g so Remark 1's denominator stays positive. For the basic law (12)
    only k_p and k_d appear in u2, so ``basic=True`` drops k_2 and the coordination term from the sums.
    """
    extra1 = 0.0 if basic else gains.k[1] + gains.k_z * gains.k_z1
    extra2 = 0.0 if basic else gains.k[3] + gains.k_z * gains.k_z2
    s1 = gains.k_p[1] + gains.k_d[1] + extra1
    s2 = gains.k_p[3] + gains.k_d[3] + extra2
    return Remark2Check(
        sums_n=(s1, s2),
        bounds_n=((2 * p.m1 + p.m3) * p.g / math.pi, (2 * p.m2 + p.m3) * p.g / math.pi),
    )


def fastest_mode_1_s(gains: EnergyGains, p: PlantParams, *, basic: bool = False) -> float:
    """The largest closed-loop rate [1/s] the improved law puts on the UAVs, for choosing a loop rate.

    Linearised about the target (atan' = 1), the coordination term (14) damps the UAVs' velocity difference
    with k_z (k_z1^2 + k_z2^2) N s/m on top of k_d: a real mode at about (k_d + k_z (k_z1^2 + k_z2^2)) / m,
    taking the lighter UAV and the stiffer of the horizontal and vertical axes. For the paper's gains this
    is (12 + 10 * 200) / 10 = 201 1/s, the "eigenvalue near -200" of the notes. A zero-order-hold loop at
    period T is stable for this mode only if T < 2 / rate (docs/model.md, "Integrator").
    """
    m = min(p.m1, p.m2)
    kd = max(gains.k_d)
    if basic:
        return kd / m
    coord = max(gains.k_y * (gains.k_y1**2 + gains.k_y2**2), gains.k_z * (gains.k_z1**2 + gains.k_z2**2))
    return (kd + coord) / m


def min_loop_rate_hz(gains: EnergyGains, p: PlantParams, *, basic: bool = False) -> float:
    """The loop rate [Hz] below which the sampled law is unstable in its linearisation: rate / 2."""
    return fastest_mode_1_s(gains, p, basic=basic) / 2.0
