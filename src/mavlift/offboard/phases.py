"""Tension-up and set-down: the phases that pick a payload up off the ground and put it back down (issue 18).

The paper's law starts with the payload hanging: its model has rigid cables and no ground. A payload that lies on
the ground between the vehicles has to be picked up first, and the law's first climb did that by snapping the
cables taut (5-62 N of peak tension on PX4 against a hanging share m3 g / 2 = 2.45 N). These phases fly the
vehicles with their own small controller instead of the law (``VerticalHold``, per vehicle: a PI on the climb
rate, a PD on the horizontal position), and judge the load from what the bridge sees:

* **thrust vs. climb**: the vertical thrust the PI needs to hold the climb, low-passed (``THRUST_TAU_S``), minus
  the same thrust measured while the cables were still slack (the first ``BASELINE_M`` of the climb): the load each
  vehicle carries [N]. It rises by m3 g / 2 per vehicle when the cables take the payload's weight;
* **the swing sensor's taut flag** (``px4.SWING_FLAG_TAUT``), where the sensor reports it: both are required then.

``TensionUp``: climb at ``tension_climb_m_s`` to the plumb positions above the payload's ends (the payload lies
midway between the vehicles' start positions, its attachments ``l0`` apart), until each vehicle carries
``tension_load_share`` of its share; then keep climbing until the payload's centre is ``lift_off_m`` above the
ground, and hand over to the law. ``SetDown``: descend at ``set_down_rate_m_s`` until the load is gone, then
``set_down_below_m`` lower, then move each vehicle ``set_down_apart_m`` outward; then the mission lands both.

Pure pieces (``load_share_n``, ``plumb_positions``; the payload's height is ``model.dynamics.payload_height_m``)
and small state classes; positions in the paper's plane (Y, Z up) [m], forces [N], times in vehicle seconds.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from mavlift.model.dynamics import payload_height_m
from mavlift.model.params import PlantParams
from mavlift.rules.settings import MissionSettings
from mavlift.rules.status import MissionStatus, Verdict

#: Time constant of the low-pass on each vehicle's vertical thrust [s] (the load estimate).
THRUST_TAU_S = 0.5
#: The slack baseline: the thrust held over this first part of the climb [m] above the start.
BASELINE_M = (0.1, 0.3)
#: A vehicle counts as moved into place when within this of its position [m].
IN_PLACE_M = 0.05
#: A vehicle is "near the taut height" while its height estimate is within this of where its cable, plumb, goes
#: taut on a payload resting on the ground (``taut_height_m``) [m]: there the climb and the descent slow to
#: ``near_ground_m_s`` (a cable snapping taut, or the payload landing, at full rate jerks it: 4.4 N at 0.15 m/s,
#: 13.5 N at 0.2 m/s on the 3-D emulator). Wide, because PX4's EKF2 height is off by up to ~0.5 m near the ground.
NEAR_GROUND_M = 0.5
#: A vehicle whose load reaches this share of m3 g / 2 has its cable taut: it waits for the other's before climbing
#: on, so that one end of the payload is not lifted first (PX4's two EKF2 heights disagree by tenths of a metre).
TAUT_SHARE = 0.3
#: Both taut, the vehicle whose load exceeds the other's by this share of m3 g / 2 stops climbing until the other's
#: catches up (linearly slowed in between).
BALANCE_SHARE = 0.3
#: A taut or slack cable is believed when its load has said so for this long [s] (and not in a phase's first
#: ``2 THRUST_TAU_S``, while the low-pass still settles): the set-down's first steps read a vehicle still moving
#: as slack on PX4, and the other descended alone.
DEBOUNCE_S = 0.5
#: The height reference runs at most this far from the vehicle's estimate [m] (a climb stalled on a taut cable
#: does not wind it up).
LEASH_M = 0.05
#: The height reference's correction of the climb rate is limited to this [m/s].
MAX_CORRECTION_M_S = 0.2


@dataclass(frozen=True)
class HoldGains:
    """``VerticalHold``'s gains: climb-rate PI (k_v [1/s], k_i [1/s^2]), horizontal PD (k_y [1/s^2], k_yd [1/s]),
    height P for a hold (k_z [1/s]) and the tilt limit [rad] of the horizontal command."""

    k_v_1_s: float = 3.0
    k_i_1_s2: float = 2.25
    k_y_1_s2: float = 1.0
    k_yd_1_s: float = 1.8
    k_z_1_s: float = 1.0
    tilt_max_rad: float = math.radians(10.0)


def load_share_n(p: PlantParams) -> float:
    """The payload's weight each vehicle carries when it hangs under both: m3 g / 2 [N]."""
    return 0.5 * p.m3 * p.g


def plumb_positions(y_start: tuple[float, float], l0_m: float) -> tuple[float, float]:
    """Where the vehicles stand above the payload's attachments when it lies midway between their start positions:
    its centre there, the attachments ``l0_m`` apart along the line from UAV 1 to UAV 2 [m]."""
    c = 0.5 * (y_start[0] + y_start[1])
    s = 1.0 if y_start[1] >= y_start[0] else -1.0
    return c - s * 0.5 * l0_m, c + s * 0.5 * l0_m


def taut_height_m(p: PlantParams, i: int, ground_z_m: float) -> float:
    """Vehicle i's height [m] at which its cable, plumb, goes taut on the payload resting on the ground: the payload's
    attachments 2 l3 above the ground (its centre l3 up, l3 below them), plus the cable (the hook offset under the
    vehicle is the plant's, unknown here: a few centimetres)."""
    return ground_z_m + 2.0 * p.l3 + (p.l1 if i == 0 else p.l2)


def near_taut(x: Sequence[float], p: PlantParams, ground_z_m: float) -> list[bool]:
    """Per vehicle, whether its height estimate is within ``NEAR_GROUND_M`` of ``taut_height_m``."""
    return [abs(x[2 * i + 1] - taut_height_m(p, i, ground_z_m)) < NEAR_GROUND_M for i in range(2)]


class VerticalHold:
    """Per vehicle: a PI on the climb rate and a PD on the horizontal position, as the force command u = (u1..u4)
    of eq. (1) (what Remark 1 turns into thrust and attitude: u_{2i} is the vertical force beyond (m_i + m3/2) g).

    The vertical thrust is m_i (g + k_v e + I), I the integral of k_i e, e = v_ref - z_dot; ``thrust_n`` its
    low-pass (the load estimate's input). ``carrying`` starts the integral at the payload's share (a handover
    from the law with the payload hanging)."""

    def __init__(self, p: PlantParams, gains: HoldGains | None = None, *, carrying: bool = False) -> None:
        self.p = p
        self.g = gains or HoldGains()
        self.m = (p.m1, p.m2)
        share = load_share_n(p)
        self.integral = [share / m if carrying else 0.0 for m in self.m]  # [m/s^2]
        self.thrust_n: list[float | None] = [None, None]
        self._i_max = [(2.0 * share) / m + 3.0 for m in self.m]
        self.z_ref: list[float] | None = None

    def rate_command(self, dt_s: float, x: list[float], v_m_s: Sequence[float],
                     leash_m: float = LEASH_M) -> tuple[float, float]:  # fmt: skip
        """The climb rates [m/s] that fly each vehicle's height reference, moved at ``v_m_s`` [m/s] (kept within
        ``LEASH_M`` of its estimate): v + k_z (z_ref - z). Anchored to the position estimate, not to EKF2's
        velocity alone (whose bias let a rate-only loop drift 0.7 m in 10 s on PX4)."""
        z = (x[1], x[3])
        if self.z_ref is None:
            self.z_ref = list(z)
        out = []
        for i in range(2):
            r = self.z_ref[i] + v_m_s[i] * dt_s
            self.z_ref[i] = max(z[i] - leash_m, min(z[i] + leash_m, r))
            lim = abs(v_m_s[i]) + MAX_CORRECTION_M_S
            out.append(max(-lim, min(lim, v_m_s[i] + self.g.k_z_1_s * (self.z_ref[i] - z[i]))))
        return out[0], out[1]

    def u(self, dt_s: float, x: list[float], v_ref_m_s: tuple[float, float], y_ref_m: tuple[float, float],
          integrate: bool = True) -> list[float]:  # fmt: skip
        """The force command for this step; ``x`` is the state [q, q_dot] (model.params.STATE)."""
        p, g = self.p, self.g
        out = [0.0, 0.0, 0.0, 0.0]
        a_max = p.g * math.tan(g.tilt_max_rad)
        for i in range(2):
            y, yd, zd = x[2 * i], x[7 + 2 * i], x[8 + 2 * i]
            e = v_ref_m_s[i] - zd
            if integrate and dt_s > 0.0:
                self.integral[i] = max(-3.0, min(self._i_max[i], self.integral[i] + g.k_i_1_s2 * e * dt_s))
            f_vert = self.m[i] * (p.g + g.k_v_1_s * e + self.integral[i])
            a_y = max(-a_max, min(a_max, g.k_y_1_s2 * (y_ref_m[i] - y) - g.k_yd_1_s * yd))
            out[2 * i] = self.m[i] * a_y
            out[2 * i + 1] = f_vert - (self.m[i] + 0.5 * p.m3) * p.g
            if integrate and dt_s > 0.0:
                prev = self.thrust_n[i]
                k = min(1.0, dt_s / THRUST_TAU_S)
                self.thrust_n[i] = f_vert if prev is None else prev + k * (f_vert - prev)
        return out

    def hold_rate(self, z_m: float, z_hold_m: float, limit_m_s: float) -> float:
        """The climb rate [m/s] that brings a vehicle to ``z_hold_m``, limited to +-``limit_m_s``."""
        return max(-limit_m_s, min(limit_m_s, self.g.k_z_1_s * (z_hold_m - z_m)))


class Latch:
    """Per vehicle, a condition latched once it has held for ``DEBOUNCE_S`` without a break (vehicle time)."""

    def __init__(self) -> None:
        self.since: list[float | None] = [None, None]
        self.on = [False, False]

    def update(self, t_s: float, cond: Sequence[bool]) -> list[bool]:
        for i in range(2):
            if self.on[i]:
                continue
            if not cond[i]:
                self.since[i] = None
            elif self.since[i] is None:
                self.since[i] = t_s
            self.on[i] = self.since[i] is not None and t_s - self.since[i] >= DEBOUNCE_S
        return list(self.on)


@dataclass
class PhaseRecord:
    """What a phase saw, for summary.json (times [s] on control.csv's axis, loads [N], heights [m])."""

    t_start_s: float | None = None
    t_load_s: float | None = None
    t_end_s: float | None = None
    baseline_n: list[float | None] = field(default_factory=lambda: [None, None])
    load_n: list[float | None] = field(default_factory=lambda: [None, None])
    climb_m: float | None = None
    taut_at_load: bool | None = None
    outcome: str = "not run"

    def as_dict(self) -> dict[str, Any]:
        return dict(vars(self))


class TensionUp:
    """The tension-up on one mission: ``update`` once per step, the force command and (when its budget runs out)
    a LOAD_NOT_FOUND verdict. Stages: ``climb`` (until each vehicle carries its share), ``lift`` (the payload up
    to ``lift_off_m``), ``done``."""

    def __init__(self, m: MissionSettings, p: PlantParams, x_start: list[float],
                 gains: HoldGains | None = None) -> None:  # fmt: skip
        self.m, self.p = m, p
        self.hold = VerticalHold(p, gains)
        self.z0 = (x_start[1], x_start[3])
        self.y_ref = plumb_positions((x_start[0], x_start[2]), p.l0)
        self.share_n = load_share_n(p)
        self.stage = "stream"
        self.t_last: float | None = None
        self._base: list[list[float]] = [[], []]
        self.taut = [False, False]  # each vehicle's cable seen taut (its load past TAUT_SHARE), latched
        self._taut = Latch()
        self.record = PhaseRecord()

    def start(self, t_s: float) -> None:
        self.stage = "climb"
        self.record.t_start_s = t_s
        self.record.outcome = "climbing"

    def plumb_ref(self, x: list[float], taut: bool | None) -> tuple[float, float]:
        """Each vehicle's horizontal reference [m]: over its end of the payload. Where the sensor reports both cables
        taut, the end is where the cable angle puts it (UAV 1's at y1 + l1 sin th1, UAV 2's at y2 - l2 sin th2,
        docs/interfaces.md), which holds them plumb whatever the position estimates say (on PX4 EKF2's horizontal
        error put a taut cable 55 deg off plumb); else the plumb positions from the start."""
        if not taut:
            return self.y_ref
        p = self.p
        return x[0] + p.l1 * math.sin(x[4]), x[2] - p.l2 * math.sin(x[5])

    def loads_n(self) -> list[float | None]:
        """Each vehicle's load estimate [N]: its held thrust above the slack baseline (None before both are known)."""
        out: list[float | None] = []
        for i in range(2):
            f, b = self.hold.thrust_n[i], self.record.baseline_n[i]
            out.append(None if f is None or b is None else f - b)
        return out

    def update(self, t_s: float, x: list[float], taut: bool | None) -> tuple[list[float], Verdict | None]:
        dt = 0.0 if self.t_last is None or self.stage == "stream" else t_s - self.t_last
        self.t_last = t_s
        m, rec, h = self.m, self.record, self.hold
        loads = self.loads_n()
        self.taut = self._taut.update(t_s, [ld is not None and ld >= TAUT_SHARE * self.share_n for ld in loads])
        # Fast through the slack baseline only: past it, slowly (PX4's EKF2 height near the ground is off by up to
        # ~0.5 m, and a vehicle truly near its taut height while its estimate says otherwise snapped its cable).
        near = [
            n or x[2 * i + 1] - self.z0[i] > BASELINE_M[1] for i, n in enumerate(near_taut(x, self.p, m.ground_z_m))
        ]
        rate = [m.near_ground_m_s if near[i] else m.tension_climb_m_s for i in range(2)]
        if self.stage == "lift":  # the load is carried, the cables are taut: no snap to fear, lift at the climb rate
            rate = [m.tension_climb_m_s] * 2
        elif all(self.taut):  # both taut, taking up the load: slowly
            rate = [m.near_ground_m_s] * 2
        # Each climbs until its cable is taut, then waits for the other's; both taut, they climb on, the one that
        # carries more slowed by how much more (the ends of the payload leave the ground together: where one
        # vehicle is truly lower, its end still rests and its load lags).
        v = [0.0 if self.taut[i] and not all(self.taut) else rate[i] for i in range(2)]
        if all(self.taut) and loads[0] is not None and loads[1] is not None:
            for i in range(2):
                excess = (loads[i] - loads[1 - i]) / (BALANCE_SHARE * self.share_n)
                v[i] *= max(0.0, min(1.0, 1.0 - excess))
        if self.stage == "stream":
            v = [0.0, 0.0]
        u = h.u(dt, x, h.rate_command(dt, x, v), self.plumb_ref(x, taut), integrate=self.stage != "stream")
        if self.stage in ("stream", "done"):
            return u, None
        climb = min(x[1] - self.z0[0], x[3] - self.z0[1])
        for i in range(2):  # the slack baseline: the thrust held over the first part of the climb
            f = h.thrust_n[i]
            if rec.baseline_n[i] is None and f is not None:
                dz = x[2 * i + 1] - self.z0[i]
                if BASELINE_M[0] <= dz <= BASELINE_M[1]:
                    self._base[i].append(f)
                elif dz > BASELINE_M[1] and self._base[i]:
                    rec.baseline_n[i] = sum(self._base[i]) / len(self._base[i])
        if self.stage == "climb":
            need = m.tension_load_share * self.share_n
            if all(ld is not None and ld >= need for ld in loads) and taut is not False:
                self.stage = "lift"
                rec.t_load_s, rec.load_n, rec.climb_m, rec.taut_at_load = t_s, loads, climb, taut
                rec.outcome = "load seen, lifting off"
            elif climb > m.tension_max_climb_m or t_s - (rec.t_start_s or t_s) > m.tension_timeout_s:
                shown = ", ".join("?" if ld is None else f"{ld:.2f}" for ld in loads)
                why = (f"tension-up: no payload weight seen after {climb:.2f} m of climb in "
                       f"{t_s - (rec.t_start_s or t_s):.1f} s (loads {shown} N of {need:.2f} N"
                       f"{'' if taut is None else ', cables ' + ('taut' if taut else 'slack')})")  # fmt: skip
                rec.outcome = "load not found"
                return u, Verdict(MissionStatus.LOAD_NOT_FOUND, why)
        elif self.stage == "lift" and payload_height_m(x, self.p) - m.ground_z_m >= m.lift_off_m:
            self.stage = "done"
            rec.t_end_s = t_s
            rec.load_n = loads
            rec.outcome = "lifted off"
        return u, None

    @property
    def done(self) -> bool:
        return self.stage == "done"


class SetDown:
    """The set-down on one mission: ``update`` once per step. Stages: ``lower`` (until the cables are slack),
    ``below`` (``set_down_below_m`` lower), ``apart`` (each vehicle ``set_down_apart_m`` outward), ``done``."""

    def __init__(self, m: MissionSettings, p: PlantParams, x: list[float], t_s: float,
                 baseline_n: list[float | None], gains: HoldGains | None = None) -> None:  # fmt: skip
        self.m, self.p = m, p
        self.hold = VerticalHold(p, gains, carrying=True)
        self.share_n = load_share_n(p)
        # The slack baseline: the tension-up's where it measured one, else the model's own weight.
        self.baseline = [b if b is not None else (p.m1, p.m2)[i] * p.g for i, b in enumerate(baseline_n)]
        self.y_ref = (x[0], x[2])
        s = 1.0 if x[2] >= x[0] else -1.0
        self.y_apart = (x[0] - s * m.set_down_apart_m, x[2] + s * m.set_down_apart_m)
        self.z_hold = (x[1], x[3])
        self.stage = "lower"
        self.slack = [False, False]  # each vehicle's cable seen slack (its load below the slack share), latched
        self._slack = Latch()
        self.carried: list[float] | None = None  # each vehicle's load [N] a second into the set-down
        self.t_last = t_s
        self.record = PhaseRecord(t_start_s=t_s, baseline_n=list(self.baseline), outcome="lowering")

    def loads_n(self) -> list[float | None]:
        return [None if f is None else f - b for f, b in zip(self.hold.thrust_n, self.baseline, strict=True)]

    def update(self, t_s: float, x: list[float], taut: bool | None) -> tuple[list[float], Verdict | None]:
        dt, self.t_last = t_s - self.t_last, t_s
        m, rec, h = self.m, self.record, self.hold
        loads = self.loads_n()
        slack_n = m.set_down_slack_share * self.share_n
        if t_s - (rec.t_start_s or t_s) >= 2 * THRUST_TAU_S:
            if self.carried is None and all(ld is not None for ld in loads):
                # What each vehicle carries now, hanging: slack is a drop from it by (1 - slack share) of m3 g / 2
                # (a drop, not a level: a baseline off by 0.75 N once left a landed payload reading loaded).
                self.carried = [max(ld, slack_n) for ld in loads]  # type: ignore[type-var]
            if self.carried is not None:
                drop = (1.0 - m.set_down_slack_share) * self.share_n
                self.slack = self._slack.update(t_s, [ld is not None and ld <= c - drop
                                                      for ld, c in zip(loads, self.carried, strict=True)])  # fmt: skip
        if self.stage == "lower":
            # Slowly from a payload estimate 2 NEAR_GROUND_M above resting on the ground (the estimate is as good as
            # the two EKF2 heights: on PX4 off by up to ~0.5 m), or within NEAR_GROUND_M of a taut height.
            low = payload_height_m(x, self.p) - m.ground_z_m - self.p.l3 < 2 * NEAR_GROUND_M
            rate = m.near_ground_m_s if low or any(near_taut(x, self.p, m.ground_z_m)) else m.set_down_rate_m_s
            # Each descends until its cable is slack, then waits for the other's (one end of the payload lands
            # first where the two height estimates disagree).
            v = [0.0 if self.slack[i] else -rate for i in range(2)]
            # No stall to wind up on the way down: the height reference is held whatever the estimate does (on PX4
            # EKF2's velocity said descending while its height rose 0.2 m, and one vehicle held a tilted payload).
            u = h.u(dt, x, h.rate_command(dt, x, v, leash_m=1.0), self.y_ref)
        else:
            v = [h.hold_rate(x[2 * i + 1], self.z_hold[i], m.set_down_rate_m_s) for i in range(2)]
            u = h.u(dt, x, (v[0], v[1]), self.y_apart if self.stage == "apart" else self.y_ref)
        if self.stage == "lower":
            if all(self.slack) and taut is not True:
                self.stage = "below"
                rec.t_load_s, rec.load_n, rec.taut_at_load = t_s, loads, taut
                self.z_hold = (x[1] - m.set_down_below_m, x[3] - m.set_down_below_m)
                rec.outcome = "cables slack"
            elif t_s - (rec.t_start_s or t_s) > m.set_down_timeout_s:
                shown = ", ".join("?" if ld is None else f"{ld:.2f}" for ld in loads)
                rec.outcome = "slack not seen"
                why = (f"set-down: cables not seen slack within {m.set_down_timeout_s:g} s (loads {shown} N; slack "
                       f"below {slack_n:.2f} N)")  # fmt: skip
                return u, Verdict(MissionStatus.SET_DOWN_FAILED, why)
        elif self.stage == "below":
            if all(abs(x[2 * i + 1] - self.z_hold[i]) < IN_PLACE_M for i in range(2)):
                self.stage = "apart"
                self.z_hold = (x[1], x[3])
        elif self.stage == "apart":
            # Moving out must not pull the payload: a cable taut again (the sensor's flag, or a load back past
            # TAUT_SHARE) ends the move where it is (on PX4 EKF2's horizontal error left a vehicle outward of its
            # end already, and the move dragged the payload at 15 N to the swing limit).
            pulled = taut is True or any(ld is not None and ld > TAUT_SHARE * self.share_n for ld in loads)
            if pulled or all(abs(x[2 * i] - self.y_apart[i]) < IN_PLACE_M for i in range(2)):
                self.stage = "done"
                rec.t_end_s = t_s
                rec.outcome = "set down, a cable pulled: landing there" if pulled else "set down, vehicles apart"
        return u, None

    @property
    def done(self) -> bool:
        return self.stage == "done"
