"""Scenario files (TOML): the paper's plant, start, targets, gains and limits, plus the flown mission's
``[[vehicle]]`` and ``[mission]`` tables; loading and validation with one-line errors naming the file and the field.

Files are read through the shared reader (``mavlift.config.files``): every table's keys and defaults are
declared below (units in the key names), so a typo or a renamed key is an error that names the key it was
meant to be. Validation of values lives in the dataclasses (``PlantParams``, ``EnergyGains``,
``MissionSettings``...); this module says where in which file a bad value came from. Every command reads a
file through the same checks: a scenario with ``[mission]`` or ``[[vehicle]]`` tables has them validated by
``load_scenario`` too, so ``simulate`` refuses what ``mission run`` refuses.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mavlift.config.files import REQUIRED, ConfigError, Table, build, defaults_of, key_file, read_toml
from mavlift.control.gains import EnergyGains, LQRGains, LQRWeights, PDGains
from mavlift.control.laws import Target, law_min_rate_hz
from mavlift.control.payload import PayloadGains, payload_bounds
from mavlift.control.registry import UnknownLawError, check_law_name
from mavlift.control.remarks import ActuatorLimits, remark2
from mavlift.errors import FieldError
from mavlift.frames import PlaneMapping, ThrustMap
from mavlift.link.urls import LinkUrlError, parse_url
from mavlift.model.params import PlantParams, State
from mavlift.offboard.settings import MissionConfig, VehicleLink, default_url
from mavlift.rules.settings import POSITIVE_SETTINGS, MissionSettings
from mavlift.sim.disturbance import Disturbance
from mavlift.sim.plant_spec import PLANT_PAYLOAD_KEYS, Plant3dSpec, QuadraticDrag
from mavlift.sim.scenario import GainSet, Scenario

__all__ = ["ConfigError", "Table", "key_file", "load_mission", "load_scenario", "read_toml", "scenario_from_dict"]

# --- the keys of every table and their defaults (REQUIRED: the file must give it) ---------------------------

ROOT_KEYS: dict[str, Any] = {
    "name": REQUIRED,  # default: the file's stem
    **dict.fromkeys(("params", "start", "target", "gains", "limits"), REQUIRED),
    **dict.fromkeys(("nominal", "sim", "mission", "vehicle"), None),
    "plant": None,  # the plant's own payload and cables, and the 3-D plant (kind = "3d"): PLANT_KEYS
    "disturbance": [],  # [[disturbance]] tables
}
PARAMS_KEYS: dict[str, Any] = defaults_of(PlantParams)  # masses [kg], lengths [m], g [m/s^2], eps [-]
START_KEYS: dict[str, Any] = {
    **dict.fromkeys(("y1", "z1", "y2", "z2"), REQUIRED),  # [m]
    "theta_deg": [0.0, 0.0, 0.0],  # th1, th2, th3 [deg]
    "velocity": [0.0, 0.0, 0.0, 0.0],  # y1, z1, y2, z2 rates [m/s]
    "theta_dot_deg_s": [0.0, 0.0, 0.0],  # [deg/s]
}
TARGET_KEYS: dict[str, Any] = dict.fromkeys(("y1d", "z1d", "y2d", "z2d"), REQUIRED)  # [m]
GAINS_KEYS: dict[str, Any] = {**dict.fromkeys(("energy", "pd", "lqr"), REQUIRED), "payload": None}
ENERGY_KEYS: dict[str, Any] = {**defaults_of(EnergyGains), "acknowledge_remark2": False}
PD_KEYS: dict[str, Any] = defaults_of(PDGains)
#: [gains.payload]: each a [Y, Z] pair; a key not given takes the default scaled to the plant
#: (``Scenario.payload_gains``).
PAYLOAD_KEYS: dict[str, Any] = {**defaults_of(PayloadGains), "acknowledge_bounds": False}
LQR_KEYS: dict[str, Any] = {
    **defaults_of(LQRWeights),
    "printed_k1": None,  # the paper's printed gain rows, both given or neither
    "printed_k2": None,
    "source": defaults_of(Scenario)["lqr_source"],  # "design" or "printed"
}
LIMITS_KEYS: dict[str, Any] = {
    "f_max_n": REQUIRED,  # per vehicle [N]
    "tilt_max_deg": REQUIRED,  # from the vertical [deg] (ActuatorLimits holds it in rad)
    "f_min_n": defaults_of(ActuatorLimits)["f_min_n"],
}
SIM_KEYS: dict[str, Any] = {
    k: v for k, v in defaults_of(Scenario).items() if k in ("duration_s", "dt_s", "output_dt_s", "control_rate_hz")
}
DISTURBANCE_KEYS: dict[str, Any] = {
    "kind": REQUIRED,  # angle_kick, angle_torque, force
    "amplitude_deg": REQUIRED,  # angle kinds: th1..th3 [deg] (angle_torque: [deg/s^2])
    "force_n": REQUIRED,  # force: on y1, z1, y2, z2 [N]
    "start_s": REQUIRED,
    "end_s": REQUIRED,  # default: start_s
}
VEHICLE_KEYS: dict[str, Any] = {
    "url": None,  # default: PX4 SITL's API port of instance i, udpin://0.0.0.0:14540+i
    "sysid": REQUIRED,  # default: i + 1
    "y_axis": "north",  # the local NED axis paper +Y runs along
    "origin": "configured",  # or "home": from the vehicles' GPS_GLOBAL_ORIGIN
    "origin_m": REQUIRED,  # paper (Y, Z) of the local NED origin [m]; default: the vehicle's start position
    "yaw_deg": 0.0,
    "max_thrust_n": None,  # or hover_thrust_norm
    "hover_thrust_norm": 0.5,  # PX4 MPC_THR_HOVER
    "signing_key_file": None,
}
MISSION_KEYS: dict[str, Any] = defaults_of(MissionSettings)  # the defaults live in MissionSettings
_SPEC = defaults_of(Plant3dSpec)
_DRAG = defaults_of(QuadraticDrag)
#: [plant]: the plant the run is flown against (mavlift.sim.plant_spec). Its payload and cables default to
#: [params] (the controller's model); the rest is the 3-D plant's (kind = "3d"), defaults from Plant3dSpec.
PLANT_KEYS: dict[str, Any] = {
    "kind": "paper",  # "paper": the 7-DOF model (offline, bundled emulator); "3d": the MuJoCo plant
    "model": None,  # the old name of kind (configfile.plant_kind_of; the commands that start a plant warn)
    **dict.fromkeys(PLANT_PAYLOAD_KEYS, None),  # m3 [kg], l0..l3 [m]; default: [params]
    "payload_inertia_kg_m2": None,  # East, North, Up [kg m^2]; default: a uniform box of mass m3
    "hook_below_m": _SPEC["hook_below_m"],  # [m]
    "payload_width_m": _SPEC["payload_width_m"],  # [m]
    **{k: list(v) if isinstance(v, tuple) else v for k, v in _DRAG.items()},  # rho [kg/m^3], Cd [-], areas [m^2]
    "wind_enu_m_s": list(_SPEC["wind_enu_m_s"]),  # [m/s]
    "gust_std_m_s": _SPEC["gust_std_m_s"],  # [m/s]
    "gust_tau_s": _SPEC["gust_tau_s"],  # [s]
    "seed": _SPEC["seed"],
    "home": None,  # [lat_deg, lon_deg, alt_m]; default: SIH's home
    "noise": _SPEC["noise"],  # "sih" or "zero"
    "gps_std_m": None,  # [horizontal, vertical] [m]; default: SIH's
    "rt_priority": _SPEC["rt_priority"],
}
_PLANT3D_ONLY = [k for k in PLANT_KEYS if k not in ("kind", "model") and k not in PLANT_PAYLOAD_KEYS]
#: Keys that are gone, and what replaced them.
_PLANT_REMOVED = {
    "drag_n_s_m": "removed: drag is quadratic in airspeed now (air_density_kg_m3, vehicle_cd, vehicle_area_m2, "
    "payload_cd, payload_area_m2; docs/plant3d.md)",
}


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML; raises ConfigError (one line) on any problem.

    A file that also carries ``[mission]`` or ``[[vehicle]]`` tables has them validated as ``load_mission``
    does (the same checks for every command), though only the scenario is returned."""
    path = Path(path)
    data = read_toml(path)
    scenario = scenario_from_dict(data, str(path), default_name=path.stem)
    if "mission" in data or "vehicle" in data:
        mission_from_dict(data, str(path), scenario, path.parent)
    return scenario


def _params(t: Table) -> PlantParams:
    kw: dict[str, Any] = {k: t.number(k, positive=True) for k in PARAMS_KEYS}
    t.done()
    return build(t, PlantParams, **kw)


def _sub(t: Table, key: str, keys: dict[str, Any]) -> Table:
    sub = t.sub(key, keys)
    assert sub is not None  # not optional: a missing table raised
    return sub


def _plant(root: Table, params: PlantParams, nominal: PlantParams | None
           ) -> tuple[PlantParams, PlantParams | None, Plant3dSpec | None]:  # fmt: skip
    """``[plant]``: the plant's own payload and cables (each defaulting to ``[params]``) and the 3-D plant's
    settings. Returns the plant's parameters, the controller's (None: the same) and the 3-D plant's spec (None:
    ``kind = "paper"``). A plant that differs from ``[params]`` is ``Scenario(params=plant, nominal=[params])``,
    the mechanism ``[nominal]`` and ``montecarlo --controller nominal`` use; [nominal] with it is refused."""
    plt = root.sub_or_empty("plant", PLANT_KEYS)
    for key, why in _PLANT_REMOVED.items():
        if plt.has(key):
            raise plt.err(key, why)
    if plt.has("model") and plt.has("kind"):
        raise plt.err("model", "the old name of plant.kind; give only kind")
    kind = plt.string("model" if plt.has("model") else "kind", ("paper", "3d"), "paper")
    if kind == "paper":
        for key in _PLANT3D_ONLY:
            if plt.has(key):
                raise plt.err(key, 'a key of the 3-D plant (kind = "3d"); this [plant] is kind = "paper"')
    over = {k: plt.number(k, positive=True) for k in PLANT_PAYLOAD_KEYS if plt.has(k)}
    if over and nominal is not None:
        first = next(iter(over))
        raise plt.err(first, "the plant's own payload and cables with [params] as the controller's model, or "
                              "[params] as the plant with [nominal] as the controller's: not both")  # fmt: skip
    plant = build(plt, PlantParams, **{**dataclasses.asdict(params), **over}) if over else params
    spec = None
    if kind == "3d":
        dk: dict[str, Any] = {k: plt.number(k) for k in ("air_density_kg_m3", "vehicle_cd", "payload_cd")}
        dk["vehicle_area_m2"] = tuple(plt.numbers("vehicle_area_m2", 3))
        if plt.has("payload_area_m2"):
            dk["payload_area_m2"] = tuple(plt.numbers("payload_area_m2", 3))
        sk: dict[str, Any] = {"drag": build(plt, QuadraticDrag, **dk)}
        for k in ("payload_inertia_kg_m2", "home"):
            if plt.has(k):
                sk[k] = tuple(plt.numbers(k, 3))
        if plt.has("gps_std_m"):
            sk["gps_std_m"] = tuple(plt.numbers("gps_std_m", 2))
        for k in ("hook_below_m", "payload_width_m", "gust_std_m_s", "gust_tau_s"):
            sk[k] = plt.number(k)
        sk["wind_enu_m_s"] = tuple(plt.numbers("wind_enu_m_s", 3))
        sk["seed"] = plt.integer("seed")
        sk["noise"] = plt.string("noise", ("sih", "zero"))
        sk["rt_priority"] = plt.integer("rt_priority")
        spec = build(plt, Plant3dSpec, **sk)
    plt.done()
    return plant, (params if over else nominal), spec


def _start(root: Table) -> State:
    st = _sub(root, "start", START_KEYS)
    q = [st.number(k) for k in ("y1", "z1", "y2", "z2")]
    th = st.numbers("theta_deg", 3)
    vel = st.numbers("velocity", 4)
    th_dot = st.numbers("theta_dot_deg_s", 3)
    st.done()
    for i, a in enumerate(th):
        if abs(a) >= 90:
            raise st.err(f"theta_deg[{i}]", f"must be inside (-90, 90) (Assumption 1), got {a}")
    return State(q=np.array([*q, *map(math.radians, th)]), q_dot=np.array([*vel, *map(math.radians, th_dot)]))


def _payload_gains(gt: Table, ctrl: PlantParams) -> tuple[PayloadGains | None, bool]:
    """``[gains.payload]`` (None if absent: the scaled defaults fly) and whether its bounds are acknowledged."""
    pt = gt.sub("payload", PAYLOAD_KEYS, optional=True)
    if pt is None:
        return None, False
    base = PayloadGains().scaled((ctrl.m1 + ctrl.m2 + ctrl.m3) / 25.0)
    kw = {k: tuple(pt.numbers(k, 2, getattr(base, k))) for k in defaults_of(PayloadGains)}
    gains = build(pt, PayloadGains, **kw)
    ack = pt.boolean("acknowledge_bounds")
    pt.done()
    return gains, ack


def _gains(root: Table, ctrl: PlantParams) -> tuple[GainSet, bool, str, bool]:
    """The laws' gains, whether a Remark-2 violation is acknowledged, where the LQR gains come from, and
    whether the payload law's bounds are acknowledged."""
    gt = _sub(root, "gains", GAINS_KEYS)
    et = _sub(gt, "energy", ENERGY_KEYS)
    scalars: dict[str, Any] = {k: et.number(k) for k in ("k_y", "k_y1", "k_y2", "k_z", "k_z1", "k_z2")}
    energy = build(et, EnergyGains, k_p=et.numbers("k_p", 4), k_d=et.numbers("k_d", 4), k=et.numbers("k", 4),
                   **scalars)  # fmt: skip
    ack = et.boolean("acknowledge_remark2")
    et.done()
    pdt = _sub(gt, "pd", PD_KEYS)
    pd = build(pdt, PDGains, k_p=pdt.numbers("k_p", 4), k_d=pdt.numbers("k_d", 4))
    pdt.done()
    lt = _sub(gt, "lqr", LQR_KEYS)
    weights = build(lt, LQRWeights, Q=lt.numbers("Q", 6), R=lt.numbers("R", 2))
    printed = None
    if lt.has("printed_k1") or lt.has("printed_k2"):
        k1, k2 = lt.numbers("printed_k1", 6, REQUIRED), lt.numbers("printed_k2", 6, REQUIRED)
        # The paper prints one pair for both UAVs (they are alike in every group).
        printed = LQRGains(k_uav1=np.array([k1, k2]), k_uav2=np.array([k1, k2]))
    lqr_source = lt.string("source", ("design", "printed"))
    if lqr_source == "printed" and printed is None:
        raise lt.err("source", "'printed' needs printed_k1 and printed_k2")
    lt.done()
    payload, payload_ack = _payload_gains(gt, ctrl)
    gt.done()
    gains = GainSet(energy=energy, pd=pd, lqr_weights=weights, lqr_printed=printed, payload=payload)
    return gains, ack, lqr_source, payload_ack


def _disturbances(root: Table) -> list[Disturbance]:
    raw_d = root.raw("disturbance")
    if not isinstance(raw_d, list):
        raise root.err("disturbance", "must be an array of tables ([[disturbance]])")
    dists = []
    for i, item in enumerate(raw_d):
        dt_ = Table(item, f"disturbance[{i}]", root.src, DISTURBANCE_KEYS)
        kind = dt_.string("kind", ("angle_kick", "angle_torque", "force"))
        key = "force_n" if kind == "force" else "amplitude_deg"
        vals = dt_.numbers(key, 4 if kind == "force" else 3)
        start_s = dt_.number("start_s")
        end_s = dt_.number("end_s", start_s)
        dt_.done()
        dists.append(build(dt_, Disturbance, kind=kind, start_s=start_s, end_s=end_s, values=vals))
    return dists


def scenario_from_dict(data: dict[str, Any], src: str, *, default_name: str = "scenario") -> Scenario:
    """Validate a parsed scenario (``src`` names the file in errors); ``[mission]`` and ``[[vehicle]]`` are
    left to ``mission_from_dict``."""
    root = Table(data, "", src, ROOT_KEYS)
    name = root.raw("name", default_name)
    if not isinstance(name, str) or not name:
        raise root.err("name", f"must be a non-empty string, got {name!r}")

    params = _params(_sub(root, "params", PARAMS_KEYS))
    nt = root.sub("nominal", PARAMS_KEYS, optional=True)
    nominal = _params(nt) if nt is not None else None
    start = _start(root)
    tt = _sub(root, "target", TARGET_KEYS)
    target = Target(*(tt.number(k) for k in TARGET_KEYS))
    tt.done()
    gains, ack, lqr_source, payload_ack = _gains(root, nominal or params)

    lim_t = _sub(root, "limits", LIMITS_KEYS)
    limits = build(
        lim_t, ActuatorLimits,
        f_max_n=tuple(lim_t.numbers("f_max_n", 2)),
        tilt_max_rad=math.radians(lim_t.number("tilt_max_deg", positive=True)),
        f_min_n=lim_t.number("f_min_n"),
        rename={"tilt_max_rad": "tilt_max_deg"},
    )  # fmt: skip
    lim_t.done()

    sim_kw: dict[str, Any] = {}
    sim_t = root.sub("sim", SIM_KEYS, optional=True)
    if sim_t is not None:
        for key in SIM_KEYS:
            if sim_t.has(key):
                sim_kw[key] = sim_t.number(key, positive=True)
        sim_t.done()

    dists = _disturbances(root)
    params, nominal, plant3d = _plant(root, params, nominal)
    # The flown mission's tables are read by mission_from_dict.
    root.used.update({"mission", "vehicle"})
    root.done()

    try:
        scenario = Scenario(
            name=name, params=params, start=start, target=target, gains=gains, limits=limits,
            disturbances=tuple(dists), nominal=nominal, acknowledge_remark2=ack,
            lqr_source=lqr_source,  # type: ignore[arg-type]
            plant3d=plant3d,
            **sim_kw,
        )  # fmt: skip
    except FieldError as exc:
        raise ConfigError(exc.problem, file=src, field=exc.field) from None

    check = remark2(gains.energy, scenario.controller_params)
    if not check.satisfied and not ack:
        raise ConfigError(
            f"violates Remark 2 ({check.describe()}); set gains.energy.acknowledge_remark2 = true to fly it anyway",
            file=src, field="gains.energy",
        )  # fmt: skip
    bounds = payload_bounds(scenario.payload_gains(), scenario.controller_params)
    if not bounds.satisfied and not payload_ack:
        raise ConfigError(
            f"the payload law's command bound reaches a vehicle's weight share ({bounds.describe()}); lower "
            "u_max[1] or set gains.payload.acknowledge_bounds = true to fly it anyway",
            file=src, field="gains.payload",
        )  # fmt: skip
    for w in scenario.geometry_warnings():
        warnings.warn(f"{src}: {w}", stacklevel=2)
    return scenario


def _signing_key(t: Table, base: Path) -> tuple[str | None, bytes | None]:
    """A vehicle's ``signing_key_file`` (relative to the config file's folder) and the key read from it."""
    name = t.raw("signing_key_file")
    if name is None:
        return None, None
    if not isinstance(name, str) or not name:
        raise t.err("signing_key_file", f"must be the path of a key file (mavlift keygen), got {name!r}")
    return key_file(t, "signing_key_file", name, base)


def load_mission(path: str | Path, urls: Sequence[str | None] = (None, None)) -> MissionConfig:
    """A scenario plus its ``[[vehicle]]`` and ``[mission]`` tables; ``urls`` override the vehicles' URLs.

    Defaults (``VEHICLE_KEYS``, ``MissionSettings``): vehicle i is sysid i+1 on PX4 SITL's API port
    (udpin://0.0.0.0:14540+i), paper Y along North, its local NED origin at its start position (where a PX4
    vehicle or the emulator boots), and hover at normalised thrust 0.5 (the emulator's default, MPC_THR_HOVER).
    """
    path = Path(path)
    data = read_toml(path)
    scenario = scenario_from_dict(data, str(path), default_name=path.stem)
    return mission_from_dict(data, str(path), scenario, path.parent, urls)


#: PlaneMapping's fields -> the [[vehicle]] keys they are read from.
_MAPPING_KEYS = {"origin_y_m": "origin_m[0]", "origin_z_m": "origin_m[1]", "yaw_rad": "yaw_deg"}


def _vehicle(t: Table, i: int, scenario: Scenario, base: Path, url_override: str | None) -> VehicleLink:
    url_text = url_override or t.raw("url")
    if url_override:
        t.raw("url")  # the command line wins; the file's value is still a known key
    try:
        url = parse_url(url_text) if url_text else default_url(i)
    except LinkUrlError as exc:
        if url_override:
            raise ConfigError(str(exc), field=f"--url for vehicle {i + 1}") from None
        raise t.err("url", str(exc)) from None
    sysid = t.number("sysid", i + 1)
    if sysid != int(sysid) or not 1 <= sysid <= 255:
        raise t.err("sysid", f"must be an integer 1..255, got {sysid:g}")
    y_axis = t.string("y_axis", ("north", "east"))
    start = scenario.start.q
    from_home = t.string("origin", ("configured", "home")) == "home"
    if from_home and i == 0:
        raise t.err("origin", "'home' places vehicle 2 relative to vehicle 1; vehicle 1 needs origin_m")
    if from_home and t.has("origin_m"):
        raise t.err("origin_m", "give origin_m or origin = 'home', not both")
    origin = t.numbers("origin_m", 2, [float(start[2 * i]), float(start[2 * i + 1])])
    yaw = math.radians(t.number("yaw_deg"))
    if t.has("max_thrust_n") and t.has("hover_thrust_norm"):
        raise t.err("max_thrust_n", "give max_thrust_n or hover_thrust_norm, not both")
    if t.has("max_thrust_n"):
        tmap = build(t, ThrustMap, max_thrust_n=t.number("max_thrust_n", positive=True))
    else:
        h = t.number("hover_thrust_norm", positive=True)
        if not h < 1:
            raise t.err("hover_thrust_norm", f"must be in (0, 1), got {h:g}")
        tmap = ThrustMap.from_hover(h, scenario.params.hover_thrust_n[i])
    signing_file, key = _signing_key(t, base)
    t.done()
    mapping = build(t, PlaneMapping, y_axis=y_axis, origin_y_m=origin[0], origin_z_m=origin[1], yaw_rad=yaw,
                    rename=_MAPPING_KEYS)  # fmt: skip
    return VehicleLink(url=url, sysid=int(sysid), mapping=mapping, thrust_map=tmap, origin_from_home=from_home,
                       signing_key_file=signing_file, signing_key=key)  # fmt: skip


def _settings(root: Table) -> MissionSettings:
    mt = root.sub_or_empty("mission", MISSION_KEYS)
    kw: dict[str, Any] = {}
    for name in POSITIVE_SETTINGS:
        if mt.has(name):
            kw[name] = mt.number(name, positive=True)
    for name in ("hold_s", "busy_poll_us", "ground_z_m", "tension_load_share", "set_down_slack_share"):
        if mt.has(name):
            kw[name] = mt.number(name)
    if mt.has("rt_priority"):
        kw["rt_priority"] = mt.integer("rt_priority")
    if mt.has("saturation_share"):
        kw["saturation_share"] = mt.number("saturation_share", positive=True)
    if mt.has("law"):
        try:  # the one check of a law name (control.registry): built-in, registered or module:Class
            kw["law"] = check_law_name(mt.raw("law"))
        except UnknownLawError as exc:
            raise mt.err("law", str(exc)) from None
    for name in ("allow_low_rate", "quiet_streams", "tension_up", "set_down"):
        if mt.has(name):
            kw[name] = mt.boolean(name)
    if mt.has("swing"):
        kw["swing"] = mt.string("swing", ("required", "disabled", "observer"))
    if mt.has("on_failsafe"):
        kw["on_failsafe"] = mt.string("on_failsafe", ("hold", "land"))
    for name in ("geofence_y_m", "geofence_z_m"):
        if mt.has(name):
            lo, hi = mt.numbers(name, 2)
            kw[name] = (lo, hi)
    mt.done()
    return build(mt, MissionSettings, **kw)


def mission_from_dict(
    data: dict[str, Any], src: str, scenario: Scenario, base: Path, urls: Sequence[str | None] = (None, None)
) -> MissionConfig:
    """Validate the ``[[vehicle]]`` and ``[mission]`` tables of a parsed file whose scenario is ``scenario``;
    ``base``: the file's folder (relative key files); ``urls`` override the vehicles' URLs."""
    root = Table(data, "", src, ROOT_KEYS)
    raw_v = root.raw("vehicle", [])
    if not isinstance(raw_v, list) or len(raw_v) > 2:
        raise root.err("vehicle", "must be at most two [[vehicle]] tables")
    links = []
    for i in range(2):
        t = Table(raw_v[i] if i < len(raw_v) else {}, f"vehicle[{i}]", src, VEHICLE_KEYS)
        links.append(_vehicle(t, i, scenario, base, urls[i] if i < len(urls) and urls[i] else None))
    if links[0].url == links[1].url and links[0].sysid == links[1].sysid:
        raise ConfigError("same URL and sysid as vehicle[0]", file=src, field="vehicle[1]")

    settings = _settings(root)
    cfg = MissionConfig(scenario=scenario, vehicles=(links[0], links[1]), mission=settings)
    tgt = scenario.target
    for y, z, label in ((tgt.y1d, tgt.z1d, "1"), (tgt.y2d, tgt.z2d, "2")):
        (ylo, yhi), (zlo, zhi) = settings.geofence_y_m, settings.geofence_z_m
        if not (ylo <= y <= yhi and zlo <= z <= zhi):
            raise ConfigError(f"UAV {label} target ({y:g}, {z:g}) is outside the geofence "
                              f"y {list(settings.geofence_y_m)}, z {list(settings.geofence_z_m)}",
                              file=src, field="target")  # fmt: skip
    # The law's own fact (``min_loop_rate_hz``, on the energy laws); building it also checks that it can be built.
    try:
        need = law_min_rate_hz(scenario.law(settings.law), scenario.controller_params)
    except UnknownLawError as exc:
        raise ConfigError(str(exc), file=src, field="mission.law") from None
    if need is not None and settings.rate_hz <= need and not settings.allow_low_rate:
        raise ConfigError(
            f"{settings.rate_hz:g} Hz is too slow for these gains: the {settings.law} law's fastest mode needs "
            f"more than {need:.0f} Hz (docs/model.md); set mission.allow_low_rate = true to fly it anyway",
            file=src, field="mission.rate_hz",
        )  # fmt: skip
    return cfg
