"""Scenario files (TOML): loading and validation with one-line errors naming the file and the field.

Every table is read through ``Table``, which knows the keys it consumed, so an unknown key (a typo) is an
error and not silently ignored. Validation itself lives in the dataclasses (``PlantParams``,
``EnergyGains``...); this module only says where in which file a bad value came from.
"""

from __future__ import annotations

import math
import tomllib
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mavlift.control.gains import EnergyGains, LQRGains, LQRWeights, PDGains
from mavlift.control.laws import LAW_NAMES, Target
from mavlift.control.remarks import ActuatorLimits, min_loop_rate_hz, remark2
from mavlift.frames import PlaneMapping, ThrustMap
from mavlift.link.urls import LinkUrlError, parse_url
from mavlift.model.params import PlantParams, State
from mavlift.offboard.settings import POSITIVE_SETTINGS, MissionConfig, MissionSettings, VehicleLink, default_url
from mavlift.sim.disturbance import Disturbance
from mavlift.sim.scenario import GainSet, Scenario


class ConfigError(ValueError):
    """A bad scenario file; ``str()`` is one line: ``FILE: FIELD: problem``."""


class Table:
    """One TOML table read field by field; remembers what it consumed so ``done()`` can refuse typos."""

    def __init__(self, data: Any, path: str, src: str) -> None:
        if not isinstance(data, dict):
            raise ConfigError(f"{src}: {path}: must be a table")
        self.data = data
        self.path = path
        self.src = src
        self.used: set[str] = set()

    def _name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def err(self, key: str, problem: str) -> ConfigError:
        return ConfigError(f"{self.src}: {self._name(key)}: {problem}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = ...) -> Any:
        self.used.add(key)
        if key not in self.data:
            if default is ...:
                raise self.err(key, "missing")
            return default
        return self.data[key]

    def number(self, key: str, default: Any = ..., *, positive: bool = False) -> float:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.err(key, f"must be a number, got {v!r}")
        v = float(v)
        if not math.isfinite(v):
            raise self.err(key, f"must be finite, got {v!r}")
        if positive and v <= 0:
            raise self.err(key, f"must be positive, got {v!r}")
        return v

    def numbers(self, key: str, n: int, default: Any = ...) -> list[float]:
        v = self.raw(key, default)
        if not isinstance(v, list) or len(v) != n:
            raise self.err(key, f"must be a list of {n} numbers, got {v!r}")
        out = []
        for i, x in enumerate(v):
            if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(float(x)):
                raise ConfigError(f"{self.src}: {self._name(key)}[{i}]: must be a finite number, got {x!r}")
            out.append(float(x))
        return out

    def boolean(self, key: str, default: Any = ...) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.err(key, f"must be true or false, got {v!r}")
        return v

    def string(self, key: str, choices: tuple[str, ...], default: Any = ...) -> str:
        v = self.raw(key, default)
        if v not in choices:
            raise self.err(key, f"must be one of {', '.join(repr(c) for c in choices)}, got {v!r}")
        return str(v)

    def sub(self, key: str, *, optional: bool = False) -> Table | None:
        self.used.add(key)
        if key not in self.data:
            if optional:
                return None
            raise self.err(key, "missing table")
        return Table(self.data[key], self._name(key), self.src)

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise self.err(extra[0], "unknown key (typo?)")


def _build(t: Table, what: str, fn: Any, **kw: Any) -> Any:
    """Construct a validated dataclass, re-raising its message with the file and table prefixed."""
    try:
        return fn(**kw)
    except ValueError as exc:
        msg = str(exc)
        field = msg.split(":", 1)[0].split(".")[-1] if ":" in msg else what
        problem = msg.split(":", 1)[1].strip() if ":" in msg else msg
        raise t.err(field, problem) from None


def read_toml(path: str | Path) -> dict[str, Any]:
    """A TOML file as a dict; ConfigError (one line, naming the file) if it is missing, unreadable or not TOML."""
    src = str(path)
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{src}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{src}: cannot read: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{src}: not valid TOML: {exc}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML; raises ConfigError (one line) on any problem."""
    return scenario_from_dict(read_toml(path), str(path), default_name=Path(path).stem)


def _params(t: Table) -> PlantParams:
    kw = {k: t.number(k, positive=True) for k in ("m1", "m2", "m3", "l0", "l1", "l2", "l3")}
    kw["g"] = t.number("g", 9.8, positive=True)
    kw["eps"] = t.number("eps", 1e-2, positive=True)
    t.done()
    return _build(t, "params", PlantParams, **kw)


def scenario_from_dict(data: dict[str, Any], src: str, *, default_name: str = "scenario") -> Scenario:
    root = Table(data, "", src)
    name = root.raw("name", default_name)
    if not isinstance(name, str) or not name:
        raise root.err("name", f"must be a non-empty string, got {name!r}")

    pt = root.sub("params")
    assert pt is not None
    params = _params(pt)
    nt = root.sub("nominal", optional=True)
    nominal = _params(nt) if nt is not None else None

    st = root.sub("start")
    assert st is not None
    q = [st.number("y1"), st.number("z1"), st.number("y2"), st.number("z2")]
    th = st.numbers("theta_deg", 3, [0.0, 0.0, 0.0])
    vel = st.numbers("velocity", 4, [0.0, 0.0, 0.0, 0.0])
    th_dot = st.numbers("theta_dot_deg_s", 3, [0.0, 0.0, 0.0])
    st.done()
    for i, a in enumerate(th):
        if abs(a) >= 90:
            raise ConfigError(f"{src}: start.theta_deg[{i}]: must be inside (-90, 90) (Assumption 1), got {a}")
    start = State(q=np.array([*q, *map(math.radians, th)]), q_dot=np.array([*vel, *map(math.radians, th_dot)]))

    tt = root.sub("target")
    assert tt is not None
    target = Target(tt.number("y1d"), tt.number("z1d"), tt.number("y2d"), tt.number("z2d"))
    tt.done()

    gt = root.sub("gains")
    assert gt is not None
    et = gt.sub("energy")
    assert et is not None
    energy = _build(
        et, "energy", EnergyGains,
        k_p=et.numbers("k_p", 4), k_d=et.numbers("k_d", 4), k=et.numbers("k", 4),
        **{k: et.number(k) for k in ("k_y", "k_y1", "k_y2", "k_z", "k_z1", "k_z2")},
    )  # fmt: skip
    ack = et.boolean("acknowledge_remark2", False)
    et.done()
    pdt = gt.sub("pd")
    assert pdt is not None
    pd = _build(pdt, "pd", PDGains, k_p=pdt.numbers("k_p", 4), k_d=pdt.numbers("k_d", 4))
    pdt.done()
    lt = gt.sub("lqr")
    assert lt is not None
    weights = _build(lt, "lqr", LQRWeights, Q=lt.numbers("Q", 6), R=lt.numbers("R", 2))
    printed = None
    if lt.has("printed_k1") or lt.has("printed_k2"):
        k1, k2 = lt.numbers("printed_k1", 6), lt.numbers("printed_k2", 6)
        # The paper prints one pair for both UAVs (they are alike in every group).
        printed = LQRGains(k_uav1=np.array([k1, k2]), k_uav2=np.array([k1, k2]))
    lqr_source = lt.string("source", ("design", "printed"), "design")
    if lqr_source == "printed" and printed is None:
        raise lt.err("source", "'printed' needs printed_k1 and printed_k2")
    lt.done()
    gt.done()

    lim_t = root.sub("limits")
    assert lim_t is not None
    limits = _build(
        lim_t, "limits", ActuatorLimits,
        f_max_n=tuple(lim_t.numbers("f_max_n", 2)),
        tilt_max_rad=math.radians(lim_t.number("tilt_max_deg", positive=True)),
        f_min_n=lim_t.number("f_min_n", 0.0),
    )  # fmt: skip
    lim_t.done()

    sim_kw: dict[str, Any] = {}
    sim_t = root.sub("sim", optional=True)
    if sim_t is not None:
        for key in ("duration_s", "dt_s", "output_dt_s", "control_rate_hz"):
            if sim_t.has(key):
                sim_kw[key] = sim_t.number(key, positive=True)
        sim_t.done()

    dists = []
    raw_d = root.raw("disturbance", [])
    if not isinstance(raw_d, list):
        raise root.err("disturbance", "must be an array of tables ([[disturbance]])")
    for i, item in enumerate(raw_d):
        dt_ = Table(item, f"disturbance[{i}]", src)
        kind = dt_.string("kind", ("angle_kick", "angle_torque", "force"))
        key = "force_n" if kind == "force" else "amplitude_deg"
        vals = dt_.numbers(key, 4 if kind == "force" else 3)
        start_s = dt_.number("start_s")
        end_s = dt_.number("end_s", start_s)
        dt_.done()
        dists.append(_build(dt_, "disturbance", Disturbance, kind=kind, start_s=start_s, end_s=end_s, values=vals))
    # The flown mission's tables are read by load_mission; a scenario alone accepts and ignores them. [plant]
    # belongs to the 3-D plant (sim_plant.px4_sim.config reads and validates it).
    root.used.update({"mission", "vehicle", "plant"})
    root.done()

    try:
        scenario = Scenario(
            name=name, params=params, start=start, target=target,
            gains=GainSet(energy=energy, pd=pd, lqr_weights=weights, lqr_printed=printed),
            limits=limits, disturbances=tuple(dists), nominal=nominal, acknowledge_remark2=ack,
            lqr_source=lqr_source,  # type: ignore[arg-type]
            **sim_kw,
        )  # fmt: skip
    except ValueError as exc:
        raise ConfigError(f"{src}: {exc}") from None

    check = remark2(energy, scenario.controller_params)
    if not check.satisfied and not ack:
        raise ConfigError(
            f"{src}: gains.energy: violates Remark 2 ({check.describe()}); "
            "set gains.energy.acknowledge_remark2 = true to fly it anyway"
        )
    for w in scenario.geometry_warnings():
        warnings.warn(f"{src}: {w}", stacklevel=2)
    return scenario


def key_file(t: Table, field: str, name: str, base: Path) -> tuple[str, bytes]:
    """A signing key file named in ``t[field]`` (``~`` expanded, relative to ``base``, the config file's folder):
    its path and the key read from it; a bad file is the field's error."""
    from mavlift.link.signing import SigningKeyError, read_key_file

    p = Path(name).expanduser()
    p = p if p.is_absolute() else base / p
    try:
        return str(p), read_key_file(p)
    except SigningKeyError as exc:
        raise t.err(field, str(exc)) from None


def _signing_key(t: Table, base: Path) -> tuple[str | None, bytes | None]:
    """A vehicle's ``signing_key_file`` (relative to the config file's folder) and the key read from it."""
    name = t.raw("signing_key_file", None)
    if name is None:
        return None, None
    if not isinstance(name, str) or not name:
        raise t.err("signing_key_file", f"must be the path of a key file (mavlift keygen), got {name!r}")
    return key_file(t, "signing_key_file", name, base)


def load_mission(path: str | Path, urls: Sequence[str | None] = (None, None)) -> MissionConfig:
    """A scenario plus its ``[[vehicle]]`` and ``[mission]`` tables; ``urls`` override the vehicles' URLs.

    Defaults: vehicle i is sysid i+1 on PX4 SITL's API port (udpin://0.0.0.0:14540+i), paper Y along
    North, its local NED origin at its start position (where a PX4 vehicle or the emulator boots), and
    hover at normalised thrust 0.5 (the emulator's default, MPC_THR_HOVER).
    """
    path = Path(path)
    src = str(path)
    data = read_toml(path)
    scenario = scenario_from_dict(data, src, default_name=path.stem)
    root = Table(data, "", src)
    raw_v = root.raw("vehicle", [])
    if not isinstance(raw_v, list) or len(raw_v) > 2:
        raise root.err("vehicle", "must be at most two [[vehicle]] tables")
    links = []
    hover = scenario.params.hover_thrust_n
    for i in range(2):
        t = Table(raw_v[i] if i < len(raw_v) else {}, f"vehicle[{i}]", src)
        from_cli = i < len(urls) and bool(urls[i])
        url_text = urls[i] if from_cli else t.raw("url", None)
        if from_cli:
            t.raw("url", None)  # the command line wins; the file's value is still a known key
        try:
            url = parse_url(url_text) if url_text else default_url(i)
        except LinkUrlError as exc:
            if from_cli:
                raise ConfigError(f"--url for vehicle {i + 1}: {exc}") from None
            raise t.err("url", str(exc)) from None
        sysid = t.number("sysid", i + 1)
        if sysid != int(sysid) or not 1 <= sysid <= 255:
            raise t.err("sysid", f"must be an integer 1..255, got {sysid:g}")
        y_axis = t.string("y_axis", ("north", "east"), "north")
        start = scenario.start.q
        from_home = t.string("origin", ("configured", "home"), "configured") == "home"
        if from_home and i == 0:
            raise t.err("origin", "'home' places vehicle 2 relative to vehicle 1; vehicle 1 needs origin_m")
        if from_home and t.has("origin_m"):
            raise t.err("origin_m", "give origin_m or origin = 'home', not both")
        origin = t.numbers("origin_m", 2, [float(start[2 * i]), float(start[2 * i + 1])])
        yaw = math.radians(t.number("yaw_deg", 0.0))
        if t.has("max_thrust_n") and t.has("hover_thrust_norm"):
            raise t.err("max_thrust_n", "give max_thrust_n or hover_thrust_norm, not both")
        if t.has("max_thrust_n"):
            tmap = _build(t, "max_thrust_n", ThrustMap, max_thrust_n=t.number("max_thrust_n", positive=True))
        else:
            h = t.number("hover_thrust_norm", 0.5, positive=True)
            if not h < 1:
                raise t.err("hover_thrust_norm", f"must be in (0, 1), got {h:g}")
            tmap = ThrustMap.from_hover(h, hover[i])
        key_file, key = _signing_key(t, path.parent)
        t.done()
        mapping = _build(t, "y_axis", PlaneMapping, y_axis=y_axis, origin_y_m=origin[0], origin_z_m=origin[1],
                         yaw_rad=yaw)  # fmt: skip
        vl = VehicleLink(url=url, sysid=int(sysid), mapping=mapping, thrust_map=tmap, origin_from_home=from_home,
                         signing_key_file=key_file, signing_key=key)  # fmt: skip
        links.append(vl)
    if links[0].url == links[1].url and links[0].sysid == links[1].sysid:
        raise ConfigError(f"{src}: vehicle[1]: same URL and sysid as vehicle[0]")

    mt = root.sub("mission", optional=True) or Table({}, "mission", src)
    kw: dict[str, Any] = {}
    for name in POSITIVE_SETTINGS:
        if mt.has(name):
            kw[name] = mt.number(name, positive=True)
    if mt.has("hold_s"):
        kw["hold_s"] = mt.number("hold_s")
    if mt.has("busy_poll_us"):
        kw["busy_poll_us"] = mt.number("busy_poll_us")
    if mt.has("saturation_share"):
        kw["saturation_share"] = mt.number("saturation_share", positive=True)
    if mt.has("law"):
        kw["law"] = mt.string("law", LAW_NAMES)
    for name in ("allow_low_rate", "quiet_streams"):
        if mt.has(name):
            kw[name] = mt.boolean(name)
    if mt.has("swing"):
        kw["swing"] = mt.string("swing", ("required", "disabled"))
    if mt.has("on_failsafe"):
        kw["on_failsafe"] = mt.string("on_failsafe", ("hold", "land"))
    for name in ("geofence_y_m", "geofence_z_m"):
        if mt.has(name):
            lo, hi = mt.numbers(name, 2)
            kw[name] = (lo, hi)
    mt.done()
    settings = _build(mt, "mission", MissionSettings, **kw)
    cfg = MissionConfig(scenario=scenario, vehicles=(links[0], links[1]), mission=settings)
    tgt = scenario.target
    for y, z, label in ((tgt.y1d, tgt.z1d, "1"), (tgt.y2d, tgt.z2d, "2")):
        (ylo, yhi), (zlo, zhi) = settings.geofence_y_m, settings.geofence_z_m
        if not (ylo <= y <= yhi and zlo <= z <= zhi):
            raise ConfigError(f"{src}: target: UAV {label} target ({y:g}, {z:g}) is outside the geofence "
                              f"y {list(settings.geofence_y_m)}, z {list(settings.geofence_z_m)}")  # fmt: skip
    if settings.law in ("energy", "energy-basic"):
        need = min_loop_rate_hz(scenario.gains.energy, scenario.controller_params, basic=settings.law == "energy-basic")
        if settings.rate_hz <= need and not settings.allow_low_rate:
            raise ConfigError(
                f"{src}: mission.rate_hz: {settings.rate_hz:g} Hz is too slow for these gains: the {settings.law} "
                f"law's fastest mode needs more than {need:.0f} Hz (docs/model.md); "
                "set mission.allow_low_rate = true to fly it anyway"
            )
    return cfg
