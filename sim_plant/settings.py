"""The emulator's settings as typed values (frozen, validated): network ports, home position, clock, autopilot
parameters, PX4-like fidelity switches, telemetry rates, the swing sensor, faults, the plant and signing.
``sim_plant.config`` reads them from TOML (``configs/emulator.toml`` documents every key).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Literal

from mavlift.errors import FieldError
from mavlift.link.px4 import SWING_COMPONENT_ID
from sim_plant.plant import PlantConfig
from sim_plant.plant3d.config import Plant3dConfig


def _port(v: int, owner: str, key: str) -> None:
    if not (isinstance(v, int) and not isinstance(v, bool) and 0 <= v <= 65535):
        raise FieldError(owner, key, f"must be a port number 0..65535, got {v!r}")


@dataclass(frozen=True)
class NetworkConfig:
    """UDP links of the PX4 multi-vehicle SITL convention.

    ``api_*``: the offboard/API link (PX4 binds 14580+i, sends to 14540+i); ``gcs_*``: the GCS link
    (binds 18570+i, sends to 14550 for every vehicle). Each port is a base (vehicle i adds i; the GCS remote
    port is shared) or an explicit pair (vehicle 0, vehicle 1); a bind port 0 takes any free port (the
    ready lines say which). ``control_port``: the loopback sim-control socket (JSON over UDP,
    docs/emulator.md; 0 = any free port, -1 = none). ``batch``: pack the messages due at one instant into
    one datagram per link (PX4 sends one message per datagram; MAVLink over UDP allows both).
    """

    bind: str = "127.0.0.1"
    remote_host: str = "127.0.0.1"
    api_bind_port: int | tuple[int, int] = 14580
    api_remote_port: int | tuple[int, int] = 14540
    gcs_enabled: bool = True
    gcs_bind_port: int | tuple[int, int] = 18570
    gcs_remote_port: int | tuple[int, int] = 14550
    control_port: int = 14600
    batch: bool = True

    def __post_init__(self) -> None:
        for name in ("api_bind_port", "api_remote_port", "gcs_bind_port", "gcs_remote_port"):
            v = getattr(self, name)
            if isinstance(v, list):
                v = tuple(v)
                object.__setattr__(self, name, v)
            for p in v if isinstance(v, tuple) else (v,):
                _port(p, "network", name)
            if isinstance(v, tuple) and len(v) != 2:
                raise FieldError("network", name, f"must be a port or a list of two ports, got {v!r}")
        if self.control_port != -1:
            _port(self.control_port, "network", "control_port")

    @staticmethod
    def _pick(v: int | tuple[int, int], i: int, shared: bool = False) -> int:
        if isinstance(v, tuple):
            return v[i]
        if v == 0 or shared:
            return v
        return v + i

    def api_ports(self, i: int) -> tuple[int, int]:
        """(bind, remote) UDP ports of vehicle i's API link."""
        return self._pick(self.api_bind_port, i), self._pick(self.api_remote_port, i)

    def gcs_ports(self, i: int) -> tuple[int, int]:
        """(bind, remote) UDP ports of vehicle i's GCS link (a base remote port is shared by all vehicles)."""
        return self._pick(self.gcs_bind_port, i), self._pick(self.gcs_remote_port, i, shared=True)


@dataclass(frozen=True)
class HomeConfig:
    """Global position of the paper frame's origin (Y = 0, Z = 0): lat/lon [deg], altitude AMSL [m].

    Each vehicle's home (where it boots, its local NED origin) is its start position placed around this
    point along the plane's mapping. Defaults: PX4 SITL's PX4_HOME_LAT/LON/ALT (Zurich, 488 m).
    """

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.lat_deg) and -89.0 < self.lat_deg < 89.0):
            raise FieldError("home", "lat_deg", f"must be in (-89, 89), got {self.lat_deg!r}")
        if not (math.isfinite(self.lon_deg) and -180.0 <= self.lon_deg <= 180.0):
            raise FieldError("home", "lon_deg", f"must be in [-180, 180], got {self.lon_deg!r}")
        if not math.isfinite(self.alt_m):
            raise FieldError("home", "alt_m", f"must be finite, got {self.alt_m!r}")


@dataclass(frozen=True)
class ClockConfig:
    """Pacing. ``free_speed``: speed-up while lockstep runs free (no vehicle armed in OFFBOARD) [x real
    time]; ``land_speed``: the same while every armed vehicle is landing (AUTO.LAND), when nothing a client
    streams is at stake and only the landing's own clock matters [x real time]; ``lockstep_timeout_s``: wall
    time a lockstep gate waits for a setpoint before it lets that vehicle run free until its next one [s];
    ``max_lag_s``: how far behind its schedule a paced run may fall before it stops trying to catch up
    [wall s]; ``lockstep_pipeline``: a setpoint answering the state of instant t takes effect one state-stream
    period after t, so the controller computes while the physics steps (docs/emulator.md); false: at t itself,
    the emulator waiting idle for every answer; ``lockstep_busy_poll_us``: how long a lockstep gate looks for
    its answer without sleeping before it blocks in select [us] (0: always block; docs/emulator.md). Paced
    runs always sleep: there a busy emulator halved a real-time client's median latency but raised its p99
    (scripts/bench_bridge.py, docs/offboard.md)."""

    free_speed: float = 4.0
    land_speed: float = 8.0
    lockstep_timeout_s: float = 0.5
    max_lag_s: float = 0.25
    lockstep_pipeline: bool = True
    lockstep_busy_poll_us: float = 300.0

    def __post_init__(self) -> None:
        for name in ("free_speed", "land_speed", "lockstep_timeout_s", "max_lag_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise FieldError("clock", name, f"must be a positive number, got {v!r}")
        bp = self.lockstep_busy_poll_us
        if not (math.isfinite(bp) and 0.0 <= bp <= 10000.0):
            raise FieldError("clock", "lockstep_busy_poll_us", f"must be in [0, 10000], got {bp!r}")


@dataclass(frozen=True)
class AutopilotConfig:
    """The emulated autopilot: its position-control rate [Hz] (Hold, Takeoff, Land, Position, offboard
    position setpoints) and initial values of PX4 parameters by name, (vehicle 0, vehicle 1)."""

    control_rate_hz: float = 100.0
    params: dict[str, tuple[float, float]] = field(default_factory=dict)

    def params_of(self, i: int) -> dict[str, float]:
        """Vehicle i's parameter overrides."""
        return {name: pair[i] for name, pair in self.params.items()}

    def __post_init__(self) -> None:
        if not (math.isfinite(self.control_rate_hz) and 1.0 <= self.control_rate_hz <= 1000.0):
            raise FieldError("autopilot", "control_rate_hz", f"must be in [1, 1000], got {self.control_rate_hz!r}")


LAND_DETECTORS = ("px4", "contact")


@dataclass(frozen=True)
class FidelityConfig:
    """PX4 behaviours the emulator copies although they cost time (docs/emulator.md, "Fidelity"), measured on
    PX4 SITL (docs/conformance.md); each is on by default and has a switch to the emulator's older, faster
    behaviour (``FAST_FIDELITY_TOML``) for tests that do not check it.

    ``heartbeat_on_change``: send a HEARTBEAT at once on a mode or arming change (PX4: only its 1 Hz tick).
    ``land_detector``: "px4" (landed after a delay on the support at low thrust: 1 s, 3.3 s in Land; disarm
    refused while not landed, e.g. at OFFBOARD thrust on the ground) or "contact" (landed = on the support).
    ``land_crawl``: Land slows to 0.3 m/s in its last metre (PX4 with SIH's rangefinder) instead of
    MPC_LAND_SPEED all the way. ``failsafe_descent``: the offboard-loss fallback to a stick mode descends at
    0.6 m/s and lands (PX4 without RC), instead of holding position. ``ekf_z_offset_m``: each vehicle's height
    estimate error at boot, added to its local z (EKF2 on SIH: -0.41 m, -0.63 m) [m]."""

    heartbeat_on_change: bool = False
    land_detector: str = "px4"
    land_crawl: bool = True
    failsafe_descent: bool = True
    ekf_z_offset_m: tuple[float, float] = (-0.41, -0.63)

    def __post_init__(self) -> None:
        if self.land_detector not in LAND_DETECTORS:
            choices = ", ".join(repr(c) for c in LAND_DETECTORS)
            raise FieldError("fidelity", "land_detector", f"must be one of {choices}, got {self.land_detector!r}")
        if not all(math.isfinite(z) and abs(z) <= 10.0 for z in self.ekf_z_offset_m):
            raise FieldError("fidelity", "ekf_z_offset_m", f"must be in [-10, 10] m, got {self.ekf_z_offset_m!r}")


#: The fast behaviour of every ``[fidelity]`` switch, as a TOML table (tests that do not check them).
FAST_FIDELITY_TOML = """
[fidelity]
heartbeat_on_change = true
land_detector = "contact"
land_crawl = false
failsafe_descent = false
ekf_z_offset_m = 0.0
"""


@dataclass(frozen=True)
class TelemetryConfig:
    """Stream-rate overrides [Hz] by message name per link kind; 0 turns a stream off. Unnamed streams keep
    PX4's defaults (``sim_plant.server.DEFAULT_RATES``)."""

    api: dict[str, float] = field(default_factory=dict)
    gcs: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class SwingSensorConfig:
    """The payload-swing sensor component (docs/interfaces.md).

    It publishes on vehicle ``vehicle``'s links (as that vehicle's system, component ``component_id``),
    sampling the true th1..th3 and rates every 1/``rate_hz`` s, adding Gaussian noise (std ``noise_deg``,
    ``noise_rate_deg_s``) and a constant ``bias_deg``, and sending each sample ``delay_s`` after it was
    taken. ``seed`` makes the noise reproducible.
    """

    enabled: bool = True
    vehicle: int = 0
    component_id: int = SWING_COMPONENT_ID
    links: tuple[str, ...] = ("api",)
    rate_hz: float = 100.0
    noise_deg: float = 0.0
    noise_rate_deg_s: float = 0.0
    bias_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    delay_s: float = 0.0
    seed: int = 1

    def __post_init__(self) -> None:
        if self.vehicle not in (0, 1):
            raise FieldError("swing_sensor", "vehicle", f"must be 0 or 1, got {self.vehicle!r}")
        if not (isinstance(self.component_id, int) and 2 <= self.component_id <= 255):
            raise FieldError("swing_sensor", "component_id", f"must be in 2..255, got {self.component_id!r}")
        if not self.links or any(k not in ("api", "gcs") for k in self.links):
            raise FieldError("swing_sensor", "links", f"must name 'api' and/or 'gcs', got {self.links!r}")
        if not (math.isfinite(self.rate_hz) and 0 < self.rate_hz <= 1000):
            raise FieldError("swing_sensor", "rate_hz", f"must be in (0, 1000], got {self.rate_hz!r}")
        for name in ("noise_deg", "noise_rate_deg_s", "delay_s"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0 <= v <= (10.0 if name == "delay_s" else 90.0)):
                raise FieldError("swing_sensor", name, f"must be >= 0 (and reasonable), got {v!r}")
        if len(self.bias_deg) != 3 or not all(math.isfinite(b) and abs(b) < 90 for b in self.bias_deg):
            raise FieldError("swing_sensor", "bias_deg", f"must be 3 finite angles, got {self.bias_deg!r}")


@dataclass(frozen=True)
class LinkFault:
    """Faults on a vehicle's links, per direction (``_down``: emulator -> client, ``_up``: client ->
    emulator): fraction of MAVLink packets lost (``loss``), one-way latency [s of emulator time], jitter (the
    scale [s] of a random extra delay per packet, ``FaultConfig.jitter_dist``), the probability a packet is
    delivered twice (``duplicate``) and the probability it is held back (``reorder``) so later ones overtake
    it."""

    loss_down: float = 0.0
    loss_up: float = 0.0
    latency_down_s: float = 0.0
    latency_up_s: float = 0.0
    jitter_down_s: float = 0.0
    jitter_up_s: float = 0.0
    duplicate_down: float = 0.0
    duplicate_up: float = 0.0
    reorder_down: float = 0.0
    reorder_up: float = 0.0

    def __post_init__(self) -> None:
        for name in ("loss_down", "loss_up", "duplicate_down", "duplicate_up", "reorder_down", "reorder_up"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and 0.0 <= v <= 1.0):
                raise FieldError("faults", name, f"must be a fraction in [0, 1], got {v!r}")
        for name in ("latency_down_s", "latency_up_s", "jitter_down_s", "jitter_up_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and 0.0 <= v <= 10.0):
                raise FieldError("faults", name, f"must be in [0, 10] s, got {v!r}")

    def down(self) -> tuple[float, float, float, float, float]:
        """(loss, latency, jitter, duplicate, reorder) emulator -> client."""
        return self.loss_down, self.latency_down_s, self.jitter_down_s, self.duplicate_down, self.reorder_down

    def up(self) -> tuple[float, float, float, float, float]:
        """(loss, latency, jitter, duplicate, reorder) client -> emulator."""
        return self.loss_up, self.latency_up_s, self.jitter_up_s, self.duplicate_up, self.reorder_up


#: LinkFault's per-direction fields (each a number or a [vehicle0, vehicle1] pair in ``[faults]``).
LINK_FAULT_KEYS: tuple[str, ...] = tuple(f.name for f in fields(LinkFault))


@dataclass(frozen=True)
class FaultConfig:
    """Faults active from the start (they can be changed at run time through the control socket).

    ``jitter_dist``: "uniform" (extra delay uniform in [0, jitter]) or "gauss" (|N(0, jitter)|).
    ``reorder_delay_s``: how long a held-back packet waits [s]; ``duplicate_delay_s``: how long after the
    original its copy arrives [s]. ``seed``: every random draw is seeded (per vehicle and direction)."""

    links: tuple[LinkFault, LinkFault] = (LinkFault(), LinkFault())
    freeze: tuple[bool, bool] = (False, False)
    freeze_mode: Literal["stale", "silent"] = "stale"
    swing_sensor_stopped: bool = False
    jitter_dist: Literal["uniform", "gauss"] = "uniform"
    reorder_delay_s: float = 0.01
    duplicate_delay_s: float = 0.002
    seed: int = 0

    def __post_init__(self) -> None:
        if self.freeze_mode not in ("stale", "silent"):
            raise FieldError("faults", "freeze_mode", f"must be 'stale' or 'silent', got {self.freeze_mode!r}")
        if self.jitter_dist not in ("uniform", "gauss"):
            raise FieldError("faults", "jitter_dist", f"must be 'uniform' or 'gauss', got {self.jitter_dist!r}")
        for name in ("reorder_delay_s", "duplicate_delay_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and 0.0 <= v <= 10.0):
                raise FieldError("faults", name, f"must be in [0, 10] s, got {v!r}")


@dataclass(frozen=True)
class PlantSetup:
    """How the physics is built: ``model`` "paper" (the paper's planar 7-DOF model, ``sim_plant.plant``: its
    config plus the plane's placement in NED) or "3d" (the MuJoCo plant, ``sim_plant.plant3d``: ``plant3d``)."""

    plant: PlantConfig = field(default_factory=PlantConfig)
    y_axis: Literal["north", "east"] = "north"
    yaw_deg: float = 0.0
    model: Literal["paper", "3d"] = "paper"
    plant3d: Plant3dConfig | None = None

    def __post_init__(self) -> None:
        if self.model not in ("paper", "3d"):
            raise FieldError("plant", "model", f"must be 'paper' or '3d', got {self.model!r}")
        if self.y_axis not in ("north", "east"):
            raise FieldError("plant", "y_axis", f"must be 'north' or 'east', got {self.y_axis!r}")
        if not math.isfinite(self.yaw_deg):
            raise FieldError("plant", "yaw_deg", f"must be finite, got {self.yaw_deg!r}")


@dataclass(frozen=True)
class SigningConfig:
    """MAVLink 2 signing per vehicle (docs/signing.md): the key files given (None = no key at boot, as PX4
    without ``mavlink-signing-key.bin``) and the keys read from them (never shown in a repr)."""

    key_files: tuple[str | None, str | None] = (None, None)
    keys: tuple[bytes | None, bytes | None] = field(default=(None, None), repr=False)


@dataclass(frozen=True)
class EmulatorConfig:
    """Everything ``python -m sim_plant`` needs besides the scenario."""

    network: NetworkConfig = field(default_factory=NetworkConfig)
    home: HomeConfig = field(default_factory=HomeConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    autopilot: AutopilotConfig = field(default_factory=AutopilotConfig)
    fidelity: FidelityConfig = field(default_factory=FidelityConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    swing_sensor: SwingSensorConfig = field(default_factory=SwingSensorConfig)
    faults: FaultConfig = field(default_factory=FaultConfig)
    plant: PlantSetup = field(default_factory=PlantSetup)
    signing: SigningConfig = field(default_factory=SigningConfig)
