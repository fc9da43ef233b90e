"""The emulator's own settings read from TOML: network ports, home position, clock, autopilot parameters,
telemetry rates, the swing sensor, faults and the plant's vehicle models, into the typed values of
``sim_plant.settings``. ``configs/emulator.toml`` documents every key.

The scenario (paper geometry, start, targets) comes from a mavlift scenario file; this file says how the
emulator presents it. Every key is optional: the defaults are PX4 SITL's (ports, rates, parameters) and
the physics helper's (``sim_plant.plant.PlantConfig``). Validation errors are one line,
``FILE: TABLE.KEY: problem`` (``mavlift.config.ConfigError``), like the scenario files'.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Any

from mavlift.config.files import ConfigError, Table, build, defaults_of, key_file, plant_kind_of, read_toml
from sim_plant.plant import GustConfig, PlantConfig, VehicleModel
from sim_plant.plant3d.config import Plant3dConfig
from sim_plant.settings import (
    LAND_DETECTORS,
    LINK_FAULT_KEYS,
    AutopilotConfig,
    ClockConfig,
    EmulatorConfig,
    FaultConfig,
    FidelityConfig,
    HomeConfig,
    LinkFault,
    NetworkConfig,
    PlantSetup,
    SigningConfig,
    SwingSensorConfig,
    TelemetryConfig,
)

__all__ = ["ConfigError", "emulator_config_from_dict", "load_emulator_config"]


# --- loading ---------------------------------------------------------------------------------------------------

# The keys of every table; their defaults are the dataclasses' (one place), a few keys renamed or in the
# units a file gives them (plant.tilt_max_deg, plant.hover_thrust).
ROOT_KEYS: dict[str, Any] = dict.fromkeys(
    ("network", "home", "clock", "autopilot", "fidelity", "telemetry", "swing_sensor", "faults", "plant", "signing"),
    None,
)
NETWORK_KEYS = defaults_of(NetworkConfig)
HOME_KEYS = defaults_of(HomeConfig)
CLOCK_KEYS = defaults_of(ClockConfig)
AUTOPILOT_KEYS = defaults_of(AutopilotConfig)  # params: PX4 parameter names (checked by the autopilot)
FIDELITY_KEYS = defaults_of(FidelityConfig)
TELEMETRY_KEYS = defaults_of(TelemetryConfig)  # api, gcs: MAVLink message names -> rate [Hz]
SWING_SENSOR_KEYS = {**defaults_of(SwingSensorConfig), "links": list(SwingSensorConfig.links)}
_F = FaultConfig()
FAULTS_KEYS: dict[str, Any] = {
    **defaults_of(LinkFault),  # each a number for both vehicles or [vehicle 0, vehicle 1]
    "freeze_vehicles": [],  # vehicle indices whose telemetry freezes from the start
    **{k: v for k, v in defaults_of(FaultConfig).items() if k not in ("links", "freeze")},
}
_V = VehicleModel()
_P = PlantConfig()
PLANT_KEYS: dict[str, Any] = {
    "tau_s": _V.tau_s,  # each vehicle key: a number for both vehicles or [vehicle 0, vehicle 1]
    "tilt_max_deg": math.degrees(_V.tilt_max_rad),
    "hover_thrust": _V.hover_thrust_norm,
    "max_thrust_n": None,  # default: from hover_thrust and the scenario's masses
    "physics_rate_hz": _P.physics_rate_hz,
    "wind_force_n": list(_P.wind_force_n),
    "gust": None,
    "y_axis": PlantSetup.y_axis,
    "yaw_deg": PlantSetup.yaw_deg,
    "kind": PlantSetup.model,  # "paper" (sim_plant.plant) or "3d" (sim_plant.plant3d), as a scenario's [plant]
    "model": PlantSetup.model,  # the old name of kind (read with a deprecation warning)
}
#: The 3-D plant's keys (``kind = "3d"``), defaults from Plant3dConfig; physics_rate_hz and tilt_max_deg are
#: shared with the paper model (a different default each).
PLANT3D_KEYS: dict[str, Any] = defaults_of(Plant3dConfig)  # None: the scenario's [plant] value
_PAPER_ONLY = [k for k in PLANT_KEYS if k not in PLANT3D_KEYS and k not in ("kind", "model")]
_3D_ONLY = [k for k in PLANT3D_KEYS if k not in PLANT_KEYS]
PLANT_KEYS.update({k: PLANT3D_KEYS[k] for k in _3D_ONLY})
GUST_KEYS = defaults_of(GustConfig)
SIGNING_KEYS: dict[str, Any] = {"key_file": ""}  # a path, or [vehicle 0, vehicle 1]; "" = no key

#: VehicleModel's fields -> the [plant] keys they are read from.
_VEHICLE_MODEL_KEYS = {"tilt_max_rad": "tilt_max_deg", "hover_thrust_norm": "hover_thrust"}


def _pair(t: Table, key: str, default: Any = ..., *, positive: bool = False) -> tuple[float, float]:
    """A number for both vehicles, or a list of two (vehicle 0, vehicle 1)."""
    if t.has(key) and isinstance(t.data[key], list):
        a, b = t.numbers(key, 2)
        vals = (a, b)
    else:
        v = t.number(key, default)
        vals = (v, v)
    if positive and not all(v > 0 for v in vals):
        raise t.err(key, f"must be positive, got {t.data.get(key)!r}")
    return vals


def _ports(t: Table, key: str) -> int | tuple[int, int]:
    v = t.raw(key)
    if isinstance(v, list):
        if len(v) != 2 or not all(isinstance(p, int) and not isinstance(p, bool) for p in v):
            raise t.err(key, f"must be a port or a list of two ports, got {v!r}")
        return (v[0], v[1])
    if isinstance(v, bool) or not isinstance(v, int):
        raise t.err(key, f"must be a port number or a list of two, got {v!r}")
    return v


def _rates(t: Table | None) -> dict[str, float]:
    if t is None:
        return {}
    out = {}
    for key in list(t.data):
        v = t.number(key)
        if v < 0:
            raise t.err(key, f"must be a rate >= 0 Hz (0 = off), got {v!r}")
        out[key.upper()] = v
    t.done()
    return out


def _signing(t: Table | None, base: Path) -> SigningConfig:
    """``[signing] key_file``: a path (both vehicles), or [vehicle 0, vehicle 1] with "" for no key; relative
    paths are taken from the config file's folder."""
    if t is None:
        return SigningConfig()
    raw = t.raw("key_file")
    t.done()
    names = raw if isinstance(raw, list) else [raw, raw]
    if len(names) != 2 or not all(isinstance(n, str) for n in names):
        raise t.err("key_file", f'must be a path or a list of two paths ("" = no key), got {raw!r}')
    files: list[str | None] = []
    keys: list[bytes | None] = []
    for n in names:
        if not n:
            files.append(None)
            keys.append(None)
            continue
        path, key = key_file(t, "key_file", n, base)
        files.append(path)
        keys.append(key)
    return SigningConfig(key_files=(files[0], files[1]), keys=(keys[0], keys[1]))


def _network(root: Table) -> NetworkConfig:
    nt = root.sub_or_empty("network", NETWORK_KEYS)
    network = build(
        nt, NetworkConfig,
        bind=nt.text("bind"), remote_host=nt.text("remote_host"),
        api_bind_port=_ports(nt, "api_bind_port"), api_remote_port=_ports(nt, "api_remote_port"),
        gcs_enabled=nt.boolean("gcs_enabled"),
        gcs_bind_port=_ports(nt, "gcs_bind_port"), gcs_remote_port=_ports(nt, "gcs_remote_port"),
        control_port=nt.integer("control_port"), batch=nt.boolean("batch"),
    )  # fmt: skip
    nt.done()
    return network


def _autopilot(root: Table) -> AutopilotConfig:
    at = root.sub_or_empty("autopilot", AUTOPILOT_KEYS)
    pt = at.sub("params", optional=True)
    params: dict[str, tuple[float, float]] = {}
    if pt is not None:
        for key in list(pt.data):
            params[key.upper()] = _pair(pt, key)  # a number for both vehicles, or [vehicle 0, vehicle 1]
        pt.done()
    autopilot = build(at, AutopilotConfig, control_rate_hz=at.number("control_rate_hz"), params=params)
    at.done()
    return autopilot


def _swing_sensor(root: Table) -> SwingSensorConfig:
    st = root.sub_or_empty("swing_sensor", SWING_SENSOR_KEYS)
    links = st.raw("links")
    if not isinstance(links, list) or not all(isinstance(x, str) for x in links):
        raise st.err("links", f"must be a list of link names ('api', 'gcs'), got {links!r}")
    swing = build(
        st, SwingSensorConfig,
        enabled=st.boolean("enabled"), vehicle=st.integer("vehicle"), component_id=st.integer("component_id"),
        links=tuple(links), rate_hz=st.number("rate_hz"), noise_deg=st.number("noise_deg"),
        noise_rate_deg_s=st.number("noise_rate_deg_s"), bias_deg=tuple(st.numbers("bias_deg", 3)),
        delay_s=st.number("delay_s"), seed=st.integer("seed"),
    )  # fmt: skip
    st.done()
    return swing


def _faults(root: Table) -> FaultConfig:
    ft = root.sub_or_empty("faults", FAULTS_KEYS)
    pairs = {k: _pair(ft, k) for k in LINK_FAULT_KEYS}
    per_vehicle: list[dict[str, Any]] = [{k: v[i] for k, v in pairs.items()} for i in range(2)]
    link_faults = tuple(build(ft, LinkFault, **kw) for kw in per_vehicle)
    freeze_raw = ft.raw("freeze_vehicles")
    if not isinstance(freeze_raw, list) or not all(v in (0, 1) and not isinstance(v, bool) for v in freeze_raw):
        raise ft.err("freeze_vehicles", f"must be a list of vehicle indices (0, 1), got {freeze_raw!r}")
    faults = build(
        ft, FaultConfig,
        links=link_faults, freeze=(0 in freeze_raw, 1 in freeze_raw),
        freeze_mode=ft.string("freeze_mode", ("stale", "silent")),
        swing_sensor_stopped=ft.boolean("swing_sensor_stopped"),
        jitter_dist=ft.string("jitter_dist", ("uniform", "gauss")),
        reorder_delay_s=ft.number("reorder_delay_s"), duplicate_delay_s=ft.number("duplicate_delay_s"),
        seed=ft.integer("seed"),
    )  # fmt: skip
    ft.done()
    return faults


def _plant_kind(plt: Table) -> str:
    """``[plant] kind``: "paper" or "3d" (``model``, its old name, still read with a deprecation warning)."""
    if plt.has("model") and plt.has("kind"):
        raise plt.err("model", "the old name of plant.kind; give only kind")
    _, note = plant_kind_of(plt.data, plt.src)
    if note is not None:
        warnings.warn(note, FutureWarning, stacklevel=2)
        return plt.string("model", ("paper", "3d"))
    return plt.string("kind", ("paper", "3d"))


def _plant3d(plt: Table) -> PlantSetup:
    """``[plant] kind = "3d"``: the 3-D plant's keys only; each physics key absent takes the scenario's."""
    for key in _PAPER_ONLY:
        if plt.has(key):
            raise plt.err(key, f'a key of kind = "paper", not of kind = "3d" (its keys: {", ".join(PLANT3D_KEYS)})')
    if plt.has("drag_n_s_m"):
        raise plt.err("drag_n_s_m", "removed: drag is quadratic in airspeed now (air_density_kg_m3, vehicle_cd, "
                                    "vehicle_area_m2, payload_cd, payload_area_m2; docs/plant3d.md)")  # fmt: skip
    d = PLANT3D_KEYS
    kw: dict[str, Any] = {}
    for key in ("hook_below_m", "payload_width_m", "air_density_kg_m3", "vehicle_cd", "payload_cd",
                "gust_std_m_s", "gust_tau_s"):  # fmt: skip
        if plt.has(key):
            kw[key] = plt.number(key)
    for key in ("wind_enu_m_s", "vehicle_area_m2", "payload_area_m2"):
        if plt.has(key):
            kw[key] = tuple(plt.numbers(key, 3))
    if plt.has("seed"):
        kw["seed"] = plt.integer("seed")
    cfg = build(
        plt, Plant3dConfig, **kw,
        physics_rate_hz=plt.number("physics_rate_hz", d["physics_rate_hz"]),
        attitude_rate_hz=plt.number("attitude_rate_hz"), tilt_max_deg=plt.number("tilt_max_deg", d["tilt_max_deg"]),
    )  # fmt: skip
    plt.done()
    return PlantSetup(model="3d", plant3d=cfg)


def _plant(root: Table) -> PlantSetup:
    plt = root.sub_or_empty("plant", PLANT_KEYS)
    if _plant_kind(plt) == "3d":
        return _plant3d(plt)
    for key in _3D_ONLY:
        if plt.has(key):
            raise plt.err(key, 'a key of kind = "3d" (the 3-D plant); this [plant] is kind = "paper"')
    tau = _pair(plt, "tau_s")
    tilt = _pair(plt, "tilt_max_deg", positive=True)
    if not all(v < 90 for v in tilt):
        raise plt.err("tilt_max_deg", f"must be in (0, 90) degrees, got {plt.data.get('tilt_max_deg')!r}")
    hover = _pair(plt, "hover_thrust", positive=True)
    max_thrust: tuple[float | None, float | None] = (None, None)
    if plt.has("max_thrust_n"):
        max_thrust = _pair(plt, "max_thrust_n", positive=True)
    vehicles = tuple(
        build(plt, VehicleModel, tau_s=tau[i], tilt_max_rad=math.radians(tilt[i]), hover_thrust_norm=hover[i],
              max_thrust_n=max_thrust[i], rename=_VEHICLE_MODEL_KEYS)
        for i in range(2)
    )  # fmt: skip
    gust = None
    gt = plt.sub("gust", GUST_KEYS, optional=True)
    if gt is not None:
        gust = build(gt, GustConfig, force_n=tuple(gt.numbers("force_n", 4)), period_s=gt.number("period_s"),
                     duration_s=gt.number("duration_s"), start_s=gt.number("start_s"))  # fmt: skip
        gt.done()
    plant_cfg = build(
        plt, PlantConfig,
        physics_rate_hz=plt.number("physics_rate_hz", positive=True), vehicles=vehicles,
        wind_force_n=tuple(plt.numbers("wind_force_n", 4)), gust=gust,
    )  # fmt: skip
    plant = build(plt, PlantSetup, plant=plant_cfg, y_axis=plt.string("y_axis", ("north", "east")),
                  yaw_deg=plt.number("yaw_deg"))  # fmt: skip
    plt.done()
    return plant


def emulator_config_from_dict(data: dict[str, Any], src: str) -> EmulatorConfig:
    """Validate a parsed emulator TOML (``src`` names it in errors)."""
    root = Table(data, "", src, ROOT_KEYS)
    network = _network(root)

    ht = root.sub_or_empty("home", HOME_KEYS)
    home = build(ht, HomeConfig, lat_deg=ht.number("lat_deg"), lon_deg=ht.number("lon_deg"), alt_m=ht.number("alt_m"))
    ht.done()

    ct = root.sub_or_empty("clock", CLOCK_KEYS)
    clock = build(ct, ClockConfig, free_speed=ct.number("free_speed"), land_speed=ct.number("land_speed"),
                  lockstep_timeout_s=ct.number("lockstep_timeout_s"), max_lag_s=ct.number("max_lag_s"),
                  lockstep_pipeline=ct.boolean("lockstep_pipeline"),
                  lockstep_busy_poll_us=ct.number("lockstep_busy_poll_us"))  # fmt: skip
    ct.done()

    autopilot = _autopilot(root)
    ft = root.sub_or_empty("fidelity", FIDELITY_KEYS)
    fidelity = build(ft, FidelityConfig, heartbeat_on_change=ft.boolean("heartbeat_on_change"),
                     land_detector=ft.string("land_detector", LAND_DETECTORS), land_crawl=ft.boolean("land_crawl"),
                     failsafe_descent=ft.boolean("failsafe_descent"),
                     ekf_z_offset_m=_pair(ft, "ekf_z_offset_m") if ft.has("ekf_z_offset_m")
                     else FidelityConfig.ekf_z_offset_m)  # fmt: skip
    ft.done()
    tt = root.sub_or_empty("telemetry", TELEMETRY_KEYS)
    telemetry = TelemetryConfig(api=_rates(tt.sub("api", optional=True)), gcs=_rates(tt.sub("gcs", optional=True)))
    tt.done()
    swing = _swing_sensor(root)
    faults = _faults(root)
    plant = _plant(root)
    signing = _signing(root.sub("signing", SIGNING_KEYS, optional=True), Path(src).parent)
    root.done()
    return EmulatorConfig(network=network, home=home, clock=clock, autopilot=autopilot, fidelity=fidelity,
                          telemetry=telemetry,
                          swing_sensor=swing, faults=faults, plant=plant, signing=signing)  # fmt: skip


def load_emulator_config(path: str | Path | None) -> EmulatorConfig:
    """Read and validate an emulator TOML; None gives the defaults. Raises ConfigError (one line)."""
    if path is None:
        return EmulatorConfig()
    return emulator_config_from_dict(read_toml(path), str(path))
