"""The emulator's MAVLink side: two PX4-like vehicles over real UDP around one plant, in one single-threaded loop.

Per vehicle i (MAVLink system ``MAV_SYS_ID`` = i+1, autopilot component 1, MAVLink 2), as PX4 multi-vehicle
SITL (``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``): an API link bound to UDP 14580+i sending to
14540+i with the "onboard" stream set, and a GCS link bound to 18570+i sending to 14550 with the "normal"
set raised as SITL raises it (``sim_plant.links``). A payload-sensor component publishes the swing estimate
(``sim_plant.swing_sensor``).

One loop owns time: it steps the plant (any ``sim_plant.backend.PlantBackend``) to the next instant anything
is due (a stream, the autopilot's control update, a sensor sample, a delayed packet), answers what arrived
meanwhile, and sends what is due, batching each link's messages of one instant into one datagram. The clock
paces it (``sim_plant.clock``); in lockstep it also waits on the gates of ``sim_plant.lockstep``.

Where each capability lives: telemetry sampling and message builders ``sim_plant.telemetry``; what each
received message does ``sim_plant.handlers`` (commands, setpoints, parameters, mission protocol, services);
the sim-control socket ``sim_plant.sim_control``; modes, arming and failsafes ``sim_plant.autopilot``; faults
``sim_plant.faults``; framing ``sim_plant.wire``. This module holds them together: setup, sending through
the fault layer, receiving (each message handled inside a guard: one message never takes the emulator down),
the tick and the loop.
"""

from __future__ import annotations

import logging
import math
import socket
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from mavlift import frames
from mavlift.config import ConfigError
from mavlift.errors import FieldError
from mavlift.frames import PlaneAttitudeMap
from mavlift.link.px4 import AUTOPILOT_COMPONENT_ID, COMPONENT_ID_ALL, ned_to_global
from mavlift.sim.scenario import Scenario
from sim_plant import receive, sim_control, wire
from sim_plant.autopilot import Autopilot, VehicleView
from sim_plant.backend import PlantBackend
from sim_plant.clock import ClockSettings, Pacer
from sim_plant.faults import DelayLine, FaultState
from sim_plant.handlers import HANDLERS
from sim_plant.links import BindError, Link, bind_udp
from sim_plant.lockstep import Lockstep
from sim_plant.params import Params, param_table
from sim_plant.plant import Plant, PlantError, default_mappings
from sim_plant.setpoints import AttitudeCommand, PlaneCommand
from sim_plant.settings import EmulatorConfig
from sim_plant.signing import VehicleSigning
from sim_plant.swing_sensor import SwingSensor
from sim_plant.telemetry import BUILDERS, DEFAULT_RATES, GATE_STREAMS, STATE_STREAMS, Sample

log = logging.getLogger("sim_plant")

_EPS_T = 1e-9

# The scalar attitude helpers under their former names here (tests/test_emulator_wire.py); they live in frames.
AttitudeMap = PlaneAttitudeMap
quat_to_euler = frames.quaternion_to_euler_scalar
ned_to_body = frames.ned_to_frd_scalar


@dataclass(frozen=True)
class Ready:
    """What a started server listens on (printed by __main__, one line per vehicle)."""

    lines: tuple[str, ...]


def planar_plant(scenario: Scenario, cfg: EmulatorConfig) -> Plant:
    """The paper's planar plant of the emulator config, each vehicle's local NED origin at its start position
    (PX4 puts it where the vehicle booted)."""
    setup = cfg.plant
    mappings = default_mappings(scenario.start, setup.y_axis, math.radians(setup.yaw_deg))
    return Plant(scenario, replace(setup.plant, mappings=mappings))


def build_plant(scenario: Scenario, cfg: EmulatorConfig, truth_log: Path | None = None) -> PlantBackend:
    """The plant the config's ``[plant] model`` names: the paper's planar model (``planar_plant``) or the 3-D
    MuJoCo plant (``sim_plant.plant3d.backend``, which writes ``truth_log`` if given). ConfigError (one line) if the
    scenario does not fit the 3-D plant or the mujoco wheel is missing."""
    setup = cfg.plant
    if setup.model == "paper":
        return planar_plant(scenario, cfg)
    try:
        from sim_plant.plant3d.backend import Plant3dBackend
    except ImportError as exc:
        raise ConfigError(
            f"plant.model: \"3d\" needs the mujoco wheel (pip install -e '.[payload3d]'): {exc}"
        ) from None
    try:
        return Plant3dBackend(scenario, setup.plant3d, truth_log=truth_log)
    except FieldError as exc:
        raise ConfigError(exc.problem, file=f"scenario {scenario.name}", field=f"{exc.owner}.{exc.key}") from None


class Server:
    """Two PX4-like vehicles over UDP around one plant. ``open()`` binds, ``run(should_stop)`` loops.

    ``plant``: the plant to drive (default: ``planar_plant(scenario, cfg)``)."""

    def __init__(self, scenario: Scenario, cfg: EmulatorConfig, clock: ClockSettings,
                 now: Callable[[], float] = time.monotonic, plant: PlantBackend | None = None) -> None:  # fmt: skip
        self.scenario = scenario
        self.cfg = cfg
        self.clock = clock
        self.wall_now = now  # wall clock [s] (pacing, gate timeouts, log rate limits)
        setup = cfg.plant
        start = scenario.start.q
        self.plant: PlantBackend = plant if plant is not None else build_plant(scenario, cfg)
        self.dt = self.plant.dt_s
        self.attitude_maps = [PlaneAttitudeMap(i, self.plant.mappings[i]) for i in range(2)]
        self.unix_epoch_us = int(time.time() * 1e6)
        # Each vehicle's local NED origin (where it boots) as a global position: its start point placed from
        # the paper frame's origin (config [home]) along the mapping, with PX4's map projection.
        self.origins: list[tuple[float, float, float]] = []
        for i in range(2):
            m0 = replace(self.plant.mappings[i], origin_y_m=0.0, origin_z_m=0.0)
            n, e, d = frames.paper_to_ned(float(start[2 * i]), float(start[2 * i + 1]), m0)
            lat, lon = ned_to_global(float(n), float(e), cfg.home.lat_deg, cfg.home.lon_deg)
            self.origins.append((lat, lon, cfg.home.alt_m - float(d)))
        self.sysids = [1, 2]
        self.autopilots: list[Autopilot] = []
        # A plant with vehicle models of its own (the 3-D plant) reports those; the paper plant's are the config's.
        vehicles = getattr(self.plant, "vehicle_models", setup.plant.vehicles)
        # Optional plant capabilities: the full local state for telemetry (a plant that is not planar) and the
        # arming state (a plant that runs the motors itself).
        self.local_state: Callable[[int], Any] | None = getattr(self.plant, "local_state", None)
        self._set_armed: Callable[[int, bool], None] | None = getattr(self.plant, "set_armed", None)
        for i in range(2):
            vm = vehicles[i]
            tm = self.plant.thrust_maps[i]
            defs = param_table(i, self.plant.params, vm.tau_s, vm.tilt_max_rad, vm.hover_thrust_norm, tm.max_thrust_n,
                               1.0 / self.plant.dt_s)  # fmt: skip
            try:
                params = Params(defs, cfg.autopilot.params_of(i))
            except ValueError as exc:
                raise ConfigError(f"vehicle {i}: {exc}") from None
            self.sysids[i] = int(params["MAV_SYS_ID"])
            self.autopilots.append(Autopilot(
                index=i, params=params, plant_params=self.plant.params,
                max_thrust_n=(self.plant.thrust_maps[0].max_thrust_n, self.plant.thrust_maps[1].max_thrust_n),
                home_y_m=float(start[2 * i]), home_z_m=float(start[2 * i + 1]), fidelity=cfg.fidelity,
            ))  # fmt: skip
        if self.sysids[0] == self.sysids[1]:
            raise ConfigError("autopilot.params.MAV_SYS_ID: the two vehicles need different system ids")
        self.faults = FaultState(cfg.faults)
        self.signing = [VehicleSigning(cfg.signing.keys[i], now) for i in range(2)]
        self.sensor = SwingSensor(cfg.swing_sensor) if cfg.swing_sensor.enabled else None
        self.links: list[list[Link]] = [[], []]
        self.link_by_sock: dict[socket.socket, Link] = {}
        self.control_sock: socket.socket | None = None
        self.last_command: list[tuple[tuple[float, float, float, float], float]] = [
            (self.attitude_maps[i].quaternion(0.0), 0.0) for i in range(2)
        ]
        self._frozen: list[Sample | None] = [None, None]
        self._samples: list[Sample | None] = [None, None]
        self._acc_cache: tuple[int, np.ndarray] | None = None
        self._pcache: dict[tuple[int, str], bytes] = {}
        self._next_ap = 0.0
        self._ap_period = 1.0 / cfg.autopilot.control_rate_hz
        # Received messages the physics sees later (uplink faults, pipelined answers): (vehicle, link, message,
        # payload); their lockstep gates were credited on arrival.
        self.uplink: DelayLine[tuple[int, Link, Any, bytes]] = DelayLine()
        self.late = False  # the setpoint being dispatched comes off the uplink DelayLine, its gate credited
        self.counters: Counter[str] = Counter()
        self.setpoint_drops: list[Counter[str]] = [Counter(), Counter()]
        self.handler_errors: Counter[str] = Counter()  # messages dropped because their handler raised, by type
        self._warned: set[str] = set()
        self.lockstep = Lockstep(clock, self.autopilots, self.counters, now)
        self.pacer = Pacer(clock.paced_speed, clock.max_lag_s, now)
        self.steps = 0
        self._gated_prev = False
        self._text_id = [0, 0]  # the last STATUSTEXT id per vehicle

    # -- setup --

    def open(self) -> Ready:
        """Bind every socket; raises BindError naming the link that could not bind."""
        net = self.cfg.network
        lines = []
        try:
            for i in range(2):
                b, r = net.api_ports(i)
                api = Link("api", i, bind_udp(net.bind, b, f"vehicle {i} API link"), (net.remote_host, r),
                           {**DEFAULT_RATES["api"], **self.cfg.telemetry.api}, net.batch, BUILDERS)  # fmt: skip
                self.links[i].append(api)
                desc = f"api udp {net.bind}:{api.local_port} -> {net.remote_host}:{r}"
                if net.gcs_enabled:
                    b, r = net.gcs_ports(i)
                    gcs = Link("gcs", i, bind_udp(net.bind, b, f"vehicle {i} GCS link"), (net.remote_host, r),
                               {**DEFAULT_RATES["gcs"], **self.cfg.telemetry.gcs}, net.batch, BUILDERS)  # fmt: skip
                    self.links[i].append(gcs)
                    desc += f", gcs udp {net.bind}:{gcs.local_port} -> {net.remote_host}:{r}"
                for k, lk in enumerate(self.links[i]):
                    lk.link_id = k
                    self.signing[i].attach(lk.decoder)
                if self.signing[i].active is not None:
                    desc += ", signing on"
                lines.append(f"vehicle {i}: sysid {self.sysids[i]} compid 1, {desc}")
            if net.control_port >= 0:
                self.control_sock = bind_udp("127.0.0.1", net.control_port, "sim-control socket")
                lines.append(f"control: udp 127.0.0.1:{self.control_sock.getsockname()[1]} (JSON)")
        except BindError:
            self.close()
            raise
        self.link_by_sock = {lk.sock: lk for links in self.links for lk in links}
        return Ready(tuple(lines))

    def close(self) -> None:
        for links in self.links:
            for link in links:
                link.sock.close()
        if self.control_sock is not None:
            self.control_sock.close()
        close_plant = getattr(self.plant, "close", None)
        if close_plant is not None:
            close_plant()  # the 3-D plant's truth log

    def links_of(self, i: int) -> list[Link]:
        return self.links[i]

    # -- state helpers --

    @property
    def t(self) -> float:
        return self.plant.t_s

    def view(self, i: int) -> VehicleView:
        return VehicleView(self.plant.plane_kinematics(i), self.plant.on_support(i))

    def accelerations(self) -> np.ndarray:
        k = self.plant.step_count
        if self._acc_cache is None or self._acc_cache[0] != k:
            self._acc_cache = (k, self.plant.accelerations())
        return self._acc_cache[1]

    def home(self, i: int) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
        """(home in local NED [m], home global (lat, lon, alt AMSL))."""
        ap = self.autopilots[i]
        n, e, d = (float(v) for v in frames.paper_to_ned(ap.home_y_m, ap.home_z_m, self.plant.mappings[i]))
        d += self.cfg.fidelity.ekf_z_offset_m[i]  # PX4 sets home from its estimate
        lat0, lon0, alt0 = self.origins[i]
        lat, lon = ned_to_global(n, e, lat0, lon0)
        return (n, e, d), (lat, lon, alt0 - d)

    def home_up_m(self, i: int) -> float:
        """Height of vehicle i's home above its local origin [m]."""
        ap = self.autopilots[i]
        return ap.home_z_m - self.plant.mappings[i].origin_z_m

    def sample(self, i: int) -> Sample:
        s = self._samples[i]
        if s is None or s.t != self.plant.t_s:
            s = self._samples[i] = Sample(self, i)
        return s

    def for_me(self, i: int, target_system: int, target_component: int, allow_broadcast: bool = False) -> bool:
        """PX4 ``evaluate_target_ok``: addressed to vehicle i's system (or 0 if allowed) and its autopilot."""
        ok_sys = target_system == self.sysids[i] or (allow_broadcast and target_system == 0)
        return ok_sys and target_component in (AUTOPILOT_COMPONENT_ID, COMPONENT_ID_ALL)

    def warn_once(self, key: str, text: str) -> bool:
        """Log ``text`` the first time ``key`` comes up; whether this was the first time."""
        if key in self._warned:
            return False
        self._warned.add(key)
        log.warning("%s", text)
        return True

    # -- sending --

    def _payload(self, i: int, name: str, s: Sample) -> bytes:
        key = (i, name)
        p = self._pcache.get(key)
        if p is None:
            p = self._pcache[key] = BUILDERS[name](self, i, s)
        return p

    def emit(self, link: Link, name: str, payload: bytes, compid: int = AUTOPILOT_COMPONENT_ID,
             content_ms: int = -1) -> None:  # fmt: skip
        """Queue one message on a link, through the fault layer (loss, latency, jitter, duplicates, reorder)."""
        i = link.vehicle
        faults = self.faults
        dues: tuple[float, ...] | None = None
        if faults.down_active[i]:
            dues = faults.deliveries(i, False, self.t, link)
            if not dues:
                return
        sg = self.signing[i].active
        if sg is None:
            fr = wire.frame(wire.spec(name), payload, link.seq(compid), self.sysids[i], compid)
        else:
            fr = sg.frame(wire.spec(name), payload, link.seq(compid), self.sysids[i], compid, link.link_id)
        if dues is None:
            link.out.append((fr, content_ms))
            return
        t = self.t
        for due in dues:
            if due > t + _EPS_T:
                link.delayed.push(due, (fr, content_ms))
            else:
                link.out.append((fr, content_ms))

    def statustext(self, i: int, severity: int, text: str) -> None:
        """One text as PX4 sends it: every STATUSTEXT numbered (id, per vehicle, from 1), a text over 50
        characters in chunks of 50 with that id and chunk_seq 0, 1, ... (measured on PX4 SITL)."""
        self._text_id[i] = self._text_id[i] % 0xFFFF + 1
        data = text.encode("ascii", "replace")
        for seq, k in enumerate(range(0, max(len(data), 1), 50)):
            payload = wire.spec("STATUSTEXT").pack(severity, data[k : k + 50], self._text_id[i], seq)
            for link in self.links[i]:
                self.emit(link, "STATUSTEXT", payload)
        log.info("vehicle %d: %s", i, text.rstrip())

    def heartbeat_now(self, i: int) -> None:
        payload = BUILDERS["HEARTBEAT"](self, i, self.sample(i))
        for link in self.links[i]:
            self.emit(link, "HEARTBEAT", payload)

    def _flush(self, i: int) -> None:
        """Send vehicle i's queued messages (the API link's stay queued while lockstep holds them); a delivered
        state datagram on the API link opens a lockstep gate."""
        t = self.t
        hold = self.lockstep.holding(i, t)
        for link in self.links[i]:
            if len(link.delayed):
                # Sent before what was queued this instant: delivered ahead of it.
                link.out[:0] = link.delayed.pop_due(t)
            if hold and link.kind == "api":
                continue
            newest = link.flush()
            if newest >= 0 and link.kind == "api":
                self.lockstep.open_gate(i, link, newest, t)

    def flush_all(self) -> None:
        for i in range(2):
            self._flush(i)

    # -- the tick: everything due at the current emulator time --

    def tick(self) -> None:
        t = self.t
        self._pcache.clear()
        receive.deliver_uplink(self)
        if t >= self._next_ap - _EPS_T:
            self._next_ap += self._ap_period
            if self._next_ap <= t:
                self._next_ap = t + self._ap_period
            for i in range(2):
                self.update_vehicle(i)
        if self.sensor is not None:
            self.sensor.tick(self, t)
        for i in range(2):
            frozen = self.faults.freeze[i]
            if frozen and self._frozen[i] is None:
                self._frozen[i] = self.sample(i)
            elif not frozen:
                self._frozen[i] = None
            for link in self.links[i]:
                if link.stream_due > t + _EPS_T:
                    continue
                for st in link.streams.values():
                    if st.next_due > t + _EPS_T:
                        continue
                    st.next_due += st.interval
                    if st.next_due <= t + _EPS_T:
                        st.next_due = t + st.interval
                    self._send_stream(i, link, st.name)
                link.refresh_due()
            self._flush(i)

    def _send_stream(self, i: int, link: Link, name: str) -> None:
        state = name in STATE_STREAMS
        if state and self.faults.freeze[i]:
            if self.faults.freeze_mode == "silent":
                return
            s = self._frozen[i]
            assert s is not None
            payload = BUILDERS[name](self, i, s)
            self.emit(link, name, payload, content_ms=s.ms if name in GATE_STREAMS else -1)
            return
        s = self.sample(i)
        self.emit(link, name, self._payload(i, name, s), content_ms=s.ms if name in GATE_STREAMS else -1)

    def update_vehicle(self, i: int, report: bool = True) -> None:
        """Run vehicle i's autopilot now and apply its command; report what changed (unless a command's
        ACK must go first: then the caller reports after it)."""
        ap = self.autopilots[i]
        cmd = ap.update(self.t, self.view(i))
        if self._set_armed is not None:
            self._set_armed(i, ap.armed)
        if cmd is not None:
            self.apply(i, cmd)
        if report:
            self.report(i)

    def report(self, i: int) -> None:
        ap = self.autopilots[i]
        for sev, text in ap.events:
            self.statustext(i, sev, text)
        ap.events.clear()
        if ap.changed:
            ap.changed = False
            if self.cfg.fidelity.heartbeat_on_change:  # PX4 shows a change only at its next 1 Hz HEARTBEAT
                self.heartbeat_now(i)

    def apply(self, i: int, cmd: PlaneCommand | AttitudeCommand) -> None:
        try:
            if isinstance(cmd, AttitudeCommand):
                self.plant.command_attitude(i, cmd.q, cmd.thrust_norm)
                self.last_command[i] = (cmd.q, cmd.thrust_norm)
            else:
                self.plant.command_plane(i, cmd.phi_rad, cmd.thrust_n)
                self.last_command[i] = (self.attitude_maps[i].quaternion(cmd.phi_rad),
                                        self.plant.thrust_maps[i].to_normalised(cmd.thrust_n))  # fmt: skip
        except ValueError as exc:
            # Cannot happen for validated input; the plant's own check is the last guard.
            self.counters["plant_rejected"] += 1
            self.warn_once(f"plant{i}", f"vehicle {i}: plant refused a command: {exc}")

    # -- receiving (``sim_plant.receive``) --

    def poll(self, timeout: float, busy_s: float = 0.0) -> None:
        """Wait up to ``timeout`` wall seconds for datagrams and handle every one that arrived; look without
        sleeping for the first ``busy_s`` of them (a lockstep gate: ``Lockstep.wait``)."""
        receive.poll(self, timeout, busy_s)

    # -- sim control --

    def control(self, req: dict[str, Any]) -> dict[str, Any]:
        """Answer one sim-control request (``sim_plant.sim_control``)."""
        return sim_control.answer(self, req)

    def stats(self) -> dict[str, Any]:
        return sim_control.stats(self)

    # -- the loop --

    def _next_event(self) -> float:
        t = self._next_ap
        for links in self.links:
            for lk in links:
                t = min(t, lk.next_due())
        if self.sensor is not None:
            t = min(t, self.sensor.next_due())
        d = self.uplink.next_due()
        if d is not None:
            t = min(t, d)
        return t

    def run(self, should_stop: Callable[[], bool]) -> None:
        """Run until ``should_stop()`` (checked at least every 50 ms of wall time)."""
        self.link_by_sock = {lk.sock: lk for links in self.links for lk in links}
        lockstep = self.lockstep
        self.pacer.rebase(self.t)
        self.tick()
        while not should_stop():
            t_next = self._next_event()
            n = max(1, math.ceil((t_next - self.t) / self.dt - 1e-6))
            target = (self.plant.step_count + n) * self.dt
            if lockstep.any_gated():
                lockstep.wait(self.t, self.poll, should_stop)
                self._gated_prev = True
                self.poll(0.0)
                # Answers that take effect now (pipelined gates) act before the physics steps on.
                receive.deliver_uplink(self)
            else:
                self.pacer.set_speed(lockstep.running_free(), self.t)
                if self._gated_prev:
                    self._gated_prev = False
                    self.pacer.rebase(self.t)
                self._wait_until(self.pacer.deadline(target), should_stop)
                self.pacer.behind(target)
            self.plant.step(n)
            self.steps += n
            self.tick()

    def _wait_until(self, deadline: float, should_stop: Callable[[], bool]) -> None:
        while True:
            rem = deadline - self.wall_now()
            if rem <= 0:
                self.poll(0.0)
                return
            self.poll(min(rem, 0.05))
            if should_stop():
                return


__all__ = ["DEFAULT_RATES", "HANDLERS", "BindError", "PlantError", "Ready", "Server", "build_plant", "planar_plant"]
