"""The swing observer: th1, th2, th3, their rates and both cables' tensions from what PX4 streams (issue 19;
docs/observer.md).

Per vehicle i the cable's pull is what the IMU's specific force says minus the rotors (world frame, the paper's
plane)::

    F_i = m_i R_i a_meas_i - f_i R_i e_thrust

with a_meas_i from HIGHRES_IMU (body FRD), R_i from ATTITUDE_QUATERNION and f_i the thrust [N] the bridge itself
commanded, lagged by the motors' time constant. An extended Kalman filter fuses those pulls with the pair's
geometry and the payload's rotational dynamics. Its state::

    x = [th1, th2, th3, v1_y, v1_z, th1_dot, th2_dot, th3_dot, b_y, b_z, d1, d2]

(angles [rad], vehicle 1's velocity [m/s], rates [rad/s], the bias [m] of the relative hook position h2 - h1 the two
position estimates give, and each vehicle's thrust-axis tilt error d_i [rad] in the plane: on PX4 the attitude
estimate and the accelerometer bias EKF2 subtracts from HIGHRES_IMU are off together by 1-2 deg, so the IMU's world
specific force is right but the rotors' direction from the estimate is not, a pull error of f_i d_i ~ 0.4 N).
Process: the planar pair's constrained dynamics with both cables taut (``pair_accelerations``: the two vehicles
under their rotors' forces, the payload on its two cables, its rotation driven by their torques about its centre),
with white accelerations for what the model lacks; the bias a slow random walk (two EKF2 height estimates drift
apart over tens of seconds). Measurements: the two pulls F1, F2 (4), vehicle 1's velocity (2), the loop closure h2 -
h1 = l1 d1 + l0 e(th3) - l2 d2 + b (2) and its rate (2). The loop closure pins two of the three angles at high rate;
the forces and the payload's torque balance fix the third and, averaged over seconds, the bias: a height
disagreement of 0.5 m between the two estimates would tilt th3 from the relative position alone by asin(0.5 / l0).

The observer says when it cannot know (``SwingEstimate.valid`` False with ``reason``): a slack cable or a payload
not yet carried (on the ground, lifting off), the filter not converged (an angle's standard deviation beyond
``max_std_deg``), or a loop-closure residual beyond its chi-square gate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

import mavlift.estimation.geometry as geo
from mavlift.errors import FieldError
from mavlift.estimation.pair_model import (
    BY,
    BZ,
    D1,
    D2,
    N_STATE,
    TH1,
    TH2,
    TH3,
    V1Y,
    V1Z,
    W1,
    W2,
    W3,
    _k_observe,
    _k_predict,
    _k_solve,
    pair_solve,
)
from mavlift.frames import PlaneMapping, quaternion_to_dcm
from mavlift.model.params import FloatArray, PlantParams

#: Body FRD thrust axis: the rotors push along -z.
_E_THRUST_FRD = np.array([0.0, 0.0, -1.0])


def _positive(name: str, v: float, zero_ok: bool = False) -> None:
    if (
        isinstance(v, bool)
        or not isinstance(v, int | float)
        or not math.isfinite(v)
        or v < 0
        or (v == 0 and not zero_ok)
    ):
        raise FieldError("observer", name, f"must be a {'non-negative' if zero_ok else 'positive'} number, got {v!r}")


@dataclass(frozen=True)
class ObserverParams:
    """The pair and payload the observer assumes, its noise model and its gates.

    Attributes
    ----------
    m1, m2 : vehicle masses [kg]; m3 : payload mass [kg].
    l0 : distance between the cables' attachments on the payload [m]; l1, l2 : cable lengths [m];
    l3 : the payload's centre below the attachments' midpoint [m].
    g : gravity [m/s^2].
    payload_inertia_kg_m2 : the payload's inertia about the out-of-plane axis through its centre [kg m^2]
        (0: a uniform box l0 x 2 l3, ``geometry.box_inertia_kg_m2``).
    hook_below_m : each cable's hook below its vehicle's centre, body frame [m].
    motor_tau_s : first-order lag of the rotors' thrust behind the commanded thrust [s].
    accel_std_m_s2 : white noise of one HIGHRES_IMU specific-force sample, per axis [m/s^2].
    rel_pos_std_m, rel_vel_std_m_s : white noise of the relative hook position / velocity from the two position
        estimates [m, m/s] (their slowly varying disagreement is the bias state, not this).
    baro_rel_std_m : white noise of the relative height from the two barometers [m] (PX4 SITL's, 1 Pa per
        sensor: 0.05 m measured, each value held over several IMU samples).
    angle_accel_std_rad_s2 : th1, th2's unmodelled angular acceleration (process noise density) [rad/s^2/sqrt(Hz)].
    tilt_accel_std_rad_s2 : th3's unmodelled angular acceleration (torque model error / I3) [rad/s^2/sqrt(Hz)].
    vehicle_accel_std_m_s2 : vehicle 1's unmodelled acceleration (thrust error, wind) [m/s^2/sqrt(Hz)].
    drag_n_s_m : linear air drag of each body [N s/m] (still air).
    slack_filter_s : time constant of the low-pass on the measured pulls that judges slack [s].
    bias_rate_std_m : random walk of the position estimates' disagreement [m/sqrt(s)].
    bias_std0_m : prior standard deviation of that disagreement [m].
    tilt_bias_rate_std_rad, tilt_bias_std0_rad : random walk [rad/sqrt(s)] and prior standard deviation [rad] of
        each vehicle's thrust-axis tilt error in the plane (the attitude estimate's error).
    slack_tension_n : a cable whose measured pull (low-passed, its downward part) is less is slack [N]; taut
        again above 1.5 x.
    lifted_fraction, lift_settle_s : the cables must carry this fraction of the payload's weight (their measured
        pulls' vertical parts), for this long [s], for an estimate (before: on the ground, lifting off); the bias
        learns only then. Carried stays carried until the fraction falls below half of it.
    converge_s : an estimate counts only once the filter has tracked this long since its last (re)start [s]: its
        covariance says little about the start's transient (the pendulum swing seen through the pulls only).
    max_std_deg : an angle whose standard deviation exceeds this is not known [deg].
    residual_gate : the loop closure's normalised innovation (chi-square, 2 dof) averaged over ``residual_window``
        updates must stay below this.
    """

    m1: float
    m2: float
    m3: float
    l0: float
    l1: float
    l2: float
    l3: float
    g: float = 9.80665
    payload_inertia_kg_m2: float = 0.0
    hook_below_m: float = 0.0
    motor_tau_s: float = 0.02
    accel_std_m_s2: tuple[float, float, float] = (0.5, 1.7, 1.4)
    rel_pos_std_m: float = 0.03
    baro_rel_std_m: float = 0.1
    rel_vel_std_m_s: float = 1.0
    angle_accel_std_rad_s2: float = 1.0
    tilt_accel_std_rad_s2: float = 1.0
    vehicle_accel_std_m_s2: float = 0.5
    drag_n_s_m: float = 0.0
    slack_filter_s: float = 0.25
    bias_rate_std_m: float = 0.01
    bias_std0_m: float = 1.0
    tilt_bias_rate_std_rad: float = 0.005
    tilt_bias_std0_rad: float = 0.035
    slack_tension_n: float = 0.6
    lifted_fraction: float = 0.7
    lift_settle_s: float = 1.0
    converge_s: float = 3.0
    max_std_deg: float = 15.0
    residual_gate: float = 6.0
    residual_window: int = 25
    inertia_kg_m2: float = field(init=False, repr=False, compare=False, default=0.0)

    def __post_init__(self) -> None:
        for n in ("m1", "m2", "m3", "l0", "l1", "l2", "l3", "g", "motor_tau_s", "rel_pos_std_m", "baro_rel_std_m",
                  "rel_vel_std_m_s", "angle_accel_std_rad_s2", "tilt_accel_std_rad_s2", "vehicle_accel_std_m_s2",
                  "bias_rate_std_m", "bias_std0_m", "tilt_bias_rate_std_rad", "tilt_bias_std0_rad", "slack_tension_n",
                  "max_std_deg", "residual_gate", "slack_filter_s", "lift_settle_s", "converge_s"):  # fmt: skip
            _positive(n, getattr(self, n))
        for n in ("payload_inertia_kg_m2", "hook_below_m", "drag_n_s_m"):
            _positive(n, getattr(self, n), zero_ok=True)
        if len(self.accel_std_m_s2) != 3:
            raise FieldError("observer", "accel_std_m_s2", f"must be 3 numbers (FRD), got {self.accel_std_m_s2!r}")
        for k, v in enumerate(self.accel_std_m_s2):
            _positive(f"accel_std_m_s2[{k}]", v)
        if not 0.0 < self.lifted_fraction <= 1.0:
            raise FieldError("observer", "lifted_fraction", f"must be in (0, 1], got {self.lifted_fraction!r}")
        if (
            isinstance(self.residual_window, bool)
            or not isinstance(self.residual_window, int)
            or self.residual_window < 1
        ):
            raise FieldError("observer", "residual_window", f"must be an integer >= 1, got {self.residual_window!r}")
        i3 = self.payload_inertia_kg_m2 or geo.box_inertia_kg_m2(self.m3, self.l0, self.l3)
        object.__setattr__(self, "inertia_kg_m2", i3)

    @classmethod
    def from_plant(cls, p: PlantParams, **kw: object) -> ObserverParams:
        """The pair and payload of a plant's parameters (paper §2), the rest from ``kw`` or the defaults."""
        return cls(m1=p.m1, m2=p.m2, m3=p.m3, l0=p.l0, l1=p.l1, l2=p.l2, l3=p.l3, g=p.g, **kw)  # type: ignore[arg-type]


@dataclass(frozen=True)
class VehicleSample:
    """One vehicle's telemetry as the observer takes it.

    Attributes
    ----------
    q_ned_frd : attitude [w, x, y, z], body FRD relative to local NED (ATTITUDE_QUATERNION).
    specific_force_frd_m_s2 : the IMU's specific force, body FRD [m/s^2] (HIGHRES_IMU xacc, yacc, zacc).
    pos_ned_m, vel_ned_m_s : the vehicle's local position and velocity estimate (LOCAL_POSITION_NED) [m, m/s].
    thrust_cmd_n : the thrust the bridge last commanded this vehicle [N] (``frames.ThrustMap.to_newtons``).
    baro_alt_m : the barometric altitude (HIGHRES_IMU pressure_alt) [m], or None where the vehicle gives none.
        With both vehicles' the observer takes the relative height from the two barometers, not from the two
        position estimates (docs/observer.md: on PX4 those drift apart by up to 0.6 m in flight).
    """

    q_ned_frd: tuple[float, float, float, float]
    specific_force_frd_m_s2: tuple[float, float, float]
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    thrust_cmd_n: float
    baro_alt_m: float | None = None


@dataclass(frozen=True)
class SwingEstimate:
    """The observer's output at one instant.

    ``theta_rad`` (th1, th2, th3) [rad], ``theta_dot_rad_s`` [rad/s], ``tension_n`` (T1, T2) [N], ``bias_m`` the
    estimated disagreement (Y, Z) [m] of the relative position, ``theta_std_rad`` the filter's standard deviations
    [rad]. ``valid`` False means the angles must not be used; ``reason`` says why ('' when valid)."""

    time_s: float
    theta_rad: tuple[float, float, float]
    theta_dot_rad_s: tuple[float, float, float]
    tension_n: tuple[float, float]
    bias_m: tuple[float, float]
    theta_std_rad: tuple[float, float, float]
    valid: bool
    reason: str


@dataclass(frozen=True)
class PlaneMeasurement:
    """Both vehicles' samples turned into the paper's plane: the cable pulls (Y, Z) [N] (what the IMU feels besides
    the rotors), the rotors' forces [N], vehicle 1's velocity [m/s], the relative hook position h2 - h1 [m] and
    velocity [m/s]; whether the relative height is the barometers'; the variances [N^2] of the pulls' Y, Z (vehicle
    1, then 2) from the IMU's per-axis noise turned into the plane by each vehicle's attitude."""

    pull1_n: tuple[float, float]
    pull2_n: tuple[float, float]
    rotor1_n: tuple[float, float]
    rotor2_n: tuple[float, float]
    vel1_m_s: tuple[float, float]
    rel_pos_m: tuple[float, float]
    rel_vel_m_s: tuple[float, float]
    height_from_baro: bool = False
    pull_var_n2: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)


def _to_plane(v_ned: FloatArray, m: PlaneMapping) -> tuple[float, float]:
    yn, ye = m.kernel_row[0], m.kernel_row[1]
    return float(v_ned[0] * yn + v_ned[1] * ye), float(-v_ned[2])


def cable_pull_ned(s: VehicleSample, mass_kg: float, thrust_n: float) -> FloatArray:
    """F = m R a_meas - f R e_thrust (NED, (3,)) [N]: the force on the vehicle that is neither gravity nor its
    rotors (the cable's pull, and air drag)."""
    R = quaternion_to_dcm(np.asarray(s.q_ned_frd, dtype=np.float64))
    return R @ (mass_kg * np.asarray(s.specific_force_frd_m_s2, dtype=np.float64) - thrust_n * _E_THRUST_FRD)


def plane_measurement(s1: VehicleSample, s2: VehicleSample, thrust_n: tuple[float, float], p: ObserverParams,
                      maps: tuple[PlaneMapping, PlaneMapping]) -> PlaneMeasurement:  # fmt: skip
    """The pulls and the relative hook position and velocity in the paper's plane, from both vehicles' samples and
    the thrust [N] each produces now (after the motor lag). The relative height is the barometers' difference
    where both samples carry one (``VehicleSample.baro_alt_m``), else the position estimates'."""
    baro = s1.baro_alt_m is not None and s2.baro_alt_m is not None
    pulls = []
    rotors = []
    hooks = []
    vels = []
    pull_var: list[float] = []
    acc_var = np.asarray(p.accel_std_m_s2, dtype=np.float64) ** 2
    for s, m, mass, f in ((s1, maps[0], p.m1, thrust_n[0]), (s2, maps[1], p.m2, thrust_n[1])):
        pulls.append(_to_plane(cable_pull_ned(s, mass, f), m))
        R = quaternion_to_dcm(np.asarray(s.q_ned_frd, dtype=np.float64))
        # the plane's Y (horizontal, in NED) and Z (up) axes in the body frame: the noise each axis sees
        for axis in (np.array([m.kernel_row[0], m.kernel_row[1], 0.0]), np.array([0.0, 0.0, -1.0])):
            b = R.T @ axis
            pull_var.append(float(mass * mass * (b * b) @ acc_var))
        rotors.append(_to_plane(R @ (f * _E_THRUST_FRD), m))
        hook = np.asarray(s.pos_ned_m, dtype=np.float64) + R @ np.array([0.0, 0.0, p.hook_below_m])
        yn, ye, _, _, oy, oz, _ = m.kernel_row
        up = float(-hook[2] + oz)
        if baro:  # the hook's height from the barometer: its altitude plus the hook's offset below the centre
            up = float(s.baro_alt_m) - float((R @ np.array([0.0, 0.0, p.hook_below_m]))[2])  # type: ignore[arg-type]
        hooks.append((float(hook[0] * yn + hook[1] * ye + oy), up))
        vels.append(_to_plane(np.asarray(s.vel_ned_m_s, dtype=np.float64), m))
    return PlaneMeasurement(
        pull1_n=pulls[0],
        pull2_n=pulls[1],
        rotor1_n=rotors[0],
        rotor2_n=rotors[1],
        vel1_m_s=vels[0],
        rel_pos_m=(hooks[1][0] - hooks[0][0], hooks[1][1] - hooks[0][1]),
        rel_vel_m_s=(vels[1][0] - vels[0][0], vels[1][1] - vels[0][1]),
        height_from_baro=baro,
        pull_var_n2=(pull_var[0], pull_var[1], pull_var[2], pull_var[3]),
    )


def pair_accelerations(x: FloatArray, u1: tuple[float, float], u2: tuple[float, float],
                       p: ObserverParams) -> tuple[FloatArray, float, float]:  # fmt: skip
    """The planar pair's constrained dynamics with both cables taut (docs/observer.md): from the state ``x`` and
    each vehicle's rotor force (Y, Z) [N], the accelerations (a1_y, a1_z [m/s^2], th1_ddot, th2_ddot, th3_ddot
    [rad/s^2]) and the tensions T1, T2 [N].

    Seven linear equations: Newton for each vehicle (the rotors, its cable, gravity, drag) and for the payload,
    Euler for the payload's rotation about its centre; vehicle 2's hook and the payload's centre follow vehicle 1's
    hook through the loop (cable 1, the payload's attachments l0 apart, cable 2), so their accelerations are those
    of vehicle 1 and the angles. Solved by the compiled ``pair_solve``."""
    z = pair_solve(float(x[TH1]), float(x[TH2]), float(x[TH3]), float(x[W1]), float(x[W2]), float(x[W3]),
                   float(x[V1Y]), float(x[V1Z]), float(u1[0]), float(u1[1]), float(u2[0]), float(u2[1]), p.m1, p.m2,
                   p.m3, p.l0, p.l1, p.l2, p.l3, p.g, p.drag_n_s_m, p.inertia_kg_m2)  # fmt: skip
    return z[0:5], float(z[5]), float(z[6])


def _kernel_params(p: ObserverParams) -> FloatArray:
    """The pair's parameters as the compiled kernels take them: m1, m2, m3, l0, l1, l2, l3, g, drag, I3."""
    return np.array([p.m1, p.m2, p.m3, p.l0, p.l1, p.l2, p.l3, p.g, p.drag_n_s_m, p.inertia_kg_m2])


def load_kernels(p: ObserverParams) -> None:
    """Load (or, after an install or an edit, compile) the filter's compiled kernels now: a first call in flight
    would stall the caller for seconds."""
    x = np.zeros(N_STATE)
    u = np.array([0.0, p.m1 * p.g, 0.0, p.m2 * p.g])
    pp = _kernel_params(p)
    _k_predict(x, u, 0.02, pp)
    _k_observe(x, u, pp)
    _k_solve(x, u, pp)


class SwingObserver:
    """The filter's state between samples: one ``update`` per pair of vehicle samples (the rate of HIGHRES_IMU).

    ``maps``: each vehicle's ``frames.PlaneMapping`` (where the paper's plane sits in its local NED)."""

    def __init__(self, params: ObserverParams, maps: tuple[PlaneMapping, PlaneMapping]) -> None:
        self.p = params
        self.maps = maps
        self._pp = _kernel_params(params)
        self.x = np.zeros(N_STATE)
        self.P = np.eye(N_STATE)
        self.P[BY:, BY:] = np.diag([params.bias_std0_m**2] * 2 + [params.tilt_bias_std0_rad**2] * 2)
        self._thrust_n: list[float] | None = None
        self._t_s: float | None = None
        self._taut = [False, False]
        self._pull_lp: list[tuple[float, float]] = [(0.0, 0.0), (0.0, 0.0)]
        self._tracking = False  # the angle states hold an estimate (both cables taut since the last start)
        self._nis: list[float] = []
        self._tension = (0.0, 0.0)
        self._carried_since: float | None = None
        self._tracking_since: float | None = None  # when the filter last (re)started on taut cables
        self.last: SwingEstimate | None = None

    # -- the filter ------------------------------------------------------------------------------------------

    def _start_tracking(self, z: PlaneMeasurement) -> None:
        """(Re)initialise the angles and rates from one measurement: th1, th2 from the (low-passed) pulls'
        directions, th3 from the loop closure with the bias as it stands (kept over a slack spell: the position
        estimates' disagreement does not change because a cable went slack)."""
        p = self.p
        x = self.x
        x[TH1] = geo.cable_angle(*self._pull_lp[0], 1)
        x[TH2] = geo.cable_angle(*self._pull_lp[1], 2)
        dz = z.rel_pos_m[1] - x[BZ] + p.l1 * math.cos(x[TH1]) - p.l2 * math.cos(x[TH2])
        x[TH3] = math.asin(max(-0.99, min(0.99, dz / p.l0)))
        x[W1] = x[W2] = x[W3] = 0.0
        x[V1Y], x[V1Z] = z.vel1_m_s
        bias_P = self.P[BY:, BY:].copy()
        self.P = np.diag([0.5**2, 0.5**2, 0.7**2, 0.3**2, 0.3**2, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
        self.P[BY:, BY:] = bias_P
        self._nis.clear()
        self._tracking = True
        self._tracking_since = self._t_s

    def _predict(self, dt: float, u: FloatArray) -> None:
        p = self.p
        self.x, F = _k_predict(self.x, u, dt, self._pp)
        Q = np.zeros((N_STATE, N_STATE))
        for pos, vel, q in ((TH1, W1, p.angle_accel_std_rad_s2), (TH2, W2, p.angle_accel_std_rad_s2),
                            (TH3, W3, p.tilt_accel_std_rad_s2)):  # fmt: skip
            qq = q * q
            Q[pos, pos], Q[pos, vel], Q[vel, pos], Q[vel, vel] = qq * dt**3 / 3, qq * dt**2 / 2, qq * dt**2 / 2, qq * dt
        Q[V1Y, V1Y] = Q[V1Z, V1Z] = p.vehicle_accel_std_m_s2**2 * dt
        Q[BY, BY] = Q[BZ, BZ] = p.bias_rate_std_m**2 * dt
        Q[D1, D1] = Q[D2, D2] = p.tilt_bias_rate_std_rad**2 * dt
        self.P = F @ self.P @ F.T + Q

    def _correct(self, z: PlaneMeasurement, u: FloatArray, learn_bias: bool) -> float:
        """One EKF update on all ten measurements; returns the loop closure's normalised innovation squared. The
        bias learns only while the cables carry the payload (``learn_bias``): at lift-off the ground still holds
        part of it, which the model does not know."""
        p = self.p
        zv = np.array([*z.pull1_n, *z.pull2_n, *z.vel1_m_s, *z.rel_pos_m, *z.rel_vel_m_s])
        h, H = _k_observe(self.x, u, self._pp)
        pv = p.rel_pos_std_m**2
        vv = p.rel_vel_std_m_s**2
        pz = p.baro_rel_std_m**2 if z.height_from_baro else pv
        R = np.diag([*z.pull_var_n2, vv / 2, vv / 2, pv, pz, vv, vv])
        y = zv - h
        S = H @ self.P @ H.T + R
        K = np.linalg.solve(S, H @ self.P).T
        if not learn_bias:  # a Schmidt ("consider") update: the bias keeps its value and its variance
            K[BY:, :] = 0.0
        self.x = self.x + K @ y
        I_KH = np.eye(N_STATE) - K @ H
        self.P = I_KH @ self.P @ I_KH.T + K @ R @ K.T  # Joseph form: P stays symmetric positive
        self.P = 0.5 * (self.P + self.P.T)
        yl = y[6:8]
        return float(yl @ np.linalg.solve(S[6:8, 6:8], yl))

    # -- the public step -------------------------------------------------------------------------------------

    def reference_on_ground(self, s1: VehicleSample, s2: VehicleSample, rel_hooks_m: tuple[float, float]) -> None:
        """Learn the position estimates' disagreement where it is measurable: both vehicles standing on the ground
        (cables slack), their hooks ``rel_hooks_m`` (Y, Z) [m] apart in truth (h2 - h1, e.g. the start's layout on
        flat ground). One Kalman update of the bias per call; ignored while the filter tracks a carried payload.

        The torque balance alone pins the payload's tilt only weakly (a nearly neutral payload: a 1 % thrust
        mismatch between the vehicles tilts its balance by ~10 deg, docs/observer.md), so the bias the
        vehicles take off with is best measured before they do."""
        if self._tracking:
            return
        z = plane_measurement(s1, s2, (s1.thrust_cmd_n, s2.thrust_cmd_n), self.p, self.maps)
        for k, idx in enumerate((BY, BZ)):
            r = self.p.baro_rel_std_m**2 if (k == 1 and z.height_from_baro) else self.p.rel_pos_std_m**2
            innov = z.rel_pos_m[k] - rel_hooks_m[k] - self.x[idx]
            pk = self.P[idx, idx]
            gain = pk / (pk + r)
            self.x[idx] += gain * innov
            self.P[idx, idx] = (1.0 - gain) * pk

    def thrust_now_n(self) -> tuple[float, float]:
        """The rotors' thrust [N] now as the observer models it (the commanded thrust through the motor lag)."""
        return (0.0, 0.0) if self._thrust_n is None else (self._thrust_n[0], self._thrust_n[1])

    def update(self, t_s: float, s1: VehicleSample, s2: VehicleSample) -> SwingEstimate:
        """Advance to time ``t_s`` [s] (vehicle time, non-decreasing) with both vehicles' newest samples."""
        p = self.p
        dt = 0.0 if self._t_s is None else t_s - self._t_s
        if dt < 0:
            raise ValueError(f"observer: time went back from {self._t_s} s to {t_s} s")
        self._t_s = t_s
        cmd = (float(s1.thrust_cmd_n), float(s2.thrust_cmd_n))
        if self._thrust_n is None:
            self._thrust_n = list(cmd)
        else:
            a = 1.0 - math.exp(-dt / p.motor_tau_s)
            for i in range(2):
                self._thrust_n[i] += a * (cmd[i] - self._thrust_n[i])
        z = plane_measurement(s1, s2, self.thrust_now_n(), p, self.maps)
        u = np.array([*z.rotor1_n, *z.rotor2_n])
        # Slack: judged on the measured pull, low-passed (one IMU sample is too noisy to say).
        a = 1.0 - math.exp(-dt / p.slack_filter_s) if dt > 0 else 1.0
        for j, f in enumerate((z.pull1_n, z.pull2_n)):
            fy, fz = self._pull_lp[j]
            self._pull_lp[j] = (fy + a * (f[0] - fy), fz + a * (f[1] - fz))
            # A cable pulls its vehicle down toward the payload: only the pull's downward part counts (a vehicle
            # standing on the ground feels the ground's push up, which is no cable).
            t = -self._pull_lp[j][1]
            if self._taut[j] and t < p.slack_tension_n:
                self._taut[j] = False
            elif not self._taut[j] and t > 1.5 * p.slack_tension_n:
                self._taut[j] = True
        # Carried above lifted_fraction, no longer below half of it: SIH's IMU noise (2 N per sample on a vehicle's
        # vertical) moves the low-passed fraction by +-0.3 in flight, and a single threshold dropped a carried payload
        # to "not carried" for a second at a time (half of one PX4 run's estimates).
        frac = self._carried_fraction()
        if self._carried_since is not None and frac < 0.5 * p.lifted_fraction:
            self._carried_since = None
        elif self._carried_since is None and frac >= p.lifted_fraction:
            self._carried_since = t_s
        if not all(self._taut):
            self._tracking = False
            slack = [j + 1 for j in range(2) if not self._taut[j]]
            reason = "cable " + " and ".join(str(j) for j in slack) + " slack"
            self._tension = (0.0, 0.0)
            return self._emit(t_s, False, reason)
        if not self._tracking:
            self._start_tracking(z)
        else:
            self._predict(dt, u)
        nis = self._correct(z, u, self._carried())
        zz = _k_solve(self.x, u, self._pp)
        self._tension = (float(zz[5]), float(zz[6]))
        self._nis.append(nis)
        if len(self._nis) > p.residual_window:
            del self._nis[0]
        return self._emit(t_s, *self._verdict())

    def _carried_fraction(self) -> float:
        """The fraction of the payload's weight the cables hold up: the measured pulls' (low-passed) vertical parts.
        Not the filter's tensions: its model has no ground, and would hold the payload up while it still lies there."""
        return -(self._pull_lp[0][1] + self._pull_lp[1][1]) / (self.p.m3 * self.p.g)

    def _carried(self) -> bool:
        """Carried for ``lift_settle_s`` now (the lift-off over)."""
        return (
            self._carried_since is not None
            and self._t_s is not None
            and (self._t_s - self._carried_since >= self.p.lift_settle_s)
        )

    def _verdict(self) -> tuple[bool, str]:
        p = self.p
        if not self._carried():
            carried = self._carried_fraction()
            return False, f"payload not carried (cables hold {carried:.0%} of its weight)"
        tracked = 0.0 if self._tracking_since is None or self._t_s is None else self._t_s - self._tracking_since
        if tracked < p.converge_s:
            return False, f"converging ({tracked:.1f} s of {p.converge_s:g} s on taut cables)"
        std = np.sqrt(np.diag(self.P)[:3])
        worst = int(np.argmax(std))
        if math.degrees(std[worst]) > p.max_std_deg:
            return False, f"th{worst + 1} not converged (std {math.degrees(std[worst]):.1f} deg)"
        if len(self._nis) == p.residual_window:
            mean_nis = sum(self._nis) / len(self._nis)
            if mean_nis > p.residual_gate:
                return False, f"loop-closure residual {mean_nis:.1f} beyond its gate {p.residual_gate:g}"
        return True, ""

    def _emit(self, t_s: float, valid: bool, reason: str) -> SwingEstimate:
        x = self.x
        std = np.sqrt(np.maximum(np.diag(self.P)[:3], 0.0))
        est = SwingEstimate(
            time_s=t_s,
            theta_rad=(float(x[TH1]), float(x[TH2]), float(x[TH3])),
            theta_dot_rad_s=(float(x[W1]), float(x[W2]), float(x[W3])),
            tension_n=self._tension,
            bias_m=(float(x[BY]), float(x[BZ])),
            theta_std_rad=(float(std[0]), float(std[1]), float(std[2])),
            valid=valid,
            reason=reason,
        )
        self.last = est
        return est
