"""The lockstep loop between the 3-D plant and PX4 SITL instances in external mode.

What PX4 does (PX4-Autopilot ``src/modules/simulation/simulator_mavlink/SimulatorMavlink.cpp``):

* ``run()``: connects as a TCP client to 127.0.0.1:4560+i, retrying every 0.5 ms until accepted; on connection it
  starts a sender thread that sends one HEARTBEAT, and sends a COMMAND_LONG SET_MESSAGE_INTERVAL for
  HIL_STATE_QUATERNION.
* ``handle_message_hil_sensor``: for the IMU with ``id`` 0, sets PX4's clock to ``time_usec`` and calls
  ``px4_lockstep_progress``: PX4's time only moves when a HIL_SENSOR arrives; PX4's startup script waits for the
  first one (``has_initialized``).
* ``send()``: whenever ``actuator_outputs_sim`` updates (the control allocator runs on every gyro sample) and
  after ``px4_lockstep_wait_for_components`` (EKF2, logger), sends HIL_ACTUATOR_CONTROLS with the outputs (motors
  0..1) and ``mode`` bit 128 when armed (controls all 0 when disarmed).

So the loop is Gazebo Classic's (``mavlink_interface.cpp pollForMAVLinkMessages``): send HIL_SENSOR at t; once a
vehicle's first HIL_ACTUATOR_CONTROLS has arrived, wait for its answer to each HIL_SENSOR before the world steps;
then step the physics to t + 4 ms. Until every vehicle has answered once (PX4 booting) the loop is paced at real
time; after that at ``speed`` x real time (0: as fast as the answers come), and the run is repeatable: the world
only ever sees commands computed from the sensors of the instant before.
"""

from __future__ import annotations

import contextlib
import logging
import math
import select
import socket
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from mavlift.errors import MavliftError
from mavlift.link import px4
from mavlift.link.busy import wait_readable
from sim_plant.plant3d.truth_log import TRUTH_COLUMNS, format_row, truth_row
from sim_plant.plant3d.world import N_VEHICLES, World3d
from sim_plant.px4_sim import sensors
from sim_plant.px4_sim.sensors import Home, SensorNoise

log = logging.getLogger("sim_plant.px4_sim")

SIM_PORT_BASE = 4560  # PX4: simulator_mavlink start -c $((4560 + px4_instance))
PAYLOAD_PORT_BASE = 14280  # PX4's onboard-payload MAVLink link binds 14280+i (px4-rc.mavlink), forwarding on
ARMED_FLAG = 128  # HIL_ACTUATOR_CONTROLS.mode bit (SimulatorMavlink.cpp mode_flag_armed)


@dataclass
class LoopTimes:
    """Where the lockstep loop's wall time goes, summed over the steps since every PX4 answered [s]."""

    steps: int = 0
    sensors_s: float = 0.0  # building and sending HIL_SENSOR / HIL_GPS / ground truth, the swing sensor
    answers_s: float = 0.0  # waiting for both PX4's HIL_ACTUATOR_CONTROLS (PX4's modules run meanwhile)
    physics_s: float = 0.0  # World3d.step: motors, wrenches, MuJoCo
    log_s: float = 0.0  # the truth log
    pace_s: float = 0.0  # sleeping to hold --speed

    def summary(self) -> str:
        total = self.sensors_s + self.answers_s + self.physics_s + self.log_s + self.pace_s
        if self.steps == 0 or total <= 0:
            return "no lockstep steps"
        parts = [("PX4 answers", self.answers_s), ("physics", self.physics_s), ("sensors", self.sensors_s),
                 ("truth log", self.log_s), ("pacing", self.pace_s)]  # fmt: skip
        per = ", ".join(f"{name} {t / self.steps * 1e6:.0f} us ({t / total:.0%})" for name, t in parts)
        return f"per step {total / self.steps * 1e6:.0f} us wall: {per}"


class SimulatorError(MavliftError, RuntimeError):
    """The simulator cannot go on (a PX4 connection lost, not connected in time, a port taken)."""


@dataclass(frozen=True)
class SimSettings:
    """Rates, pacing, noise and outputs of one simulator run. Periods in PX4 time [us]."""

    first_instance: int
    sensor_period_us: int = 4000  # 250 Hz: px4-rc.simulator sets IMU_INTEG_RATE 250 for simulators
    gps_period_us: int = 100_000  # 10 Hz
    heartbeat_period_us: int = 1_000_000
    state_period_us: int = 20_000  # HIL_STATE_QUATERNION ground truth, 50 Hz; 0 = never
    swing_rate_hz: float = 100.0
    #: where the swing sensor sends (host, port): default PX4's onboard-payload link of vehicle 0, which forwards
    #: it to the API link the bridge listens on; None = no swing sensor
    swing_target: tuple[str, int] | None = None
    swing_enabled: bool = True
    speed: float = 1.0
    #: look for PX4's answers without sleeping for up to this long before blocking in select: a wake-up costs
    #: 30-60 us on every lockstep round trip (``mavlift.link.busy``); 0 = always block
    busy_poll_us: int = 0
    connect_timeout_s: float = 120.0
    answer_timeout_s: float = 10.0
    truth_log: Path | None = None
    truth_period_us: int = 20_000
    home: Home = field(default_factory=Home)
    noise: SensorNoise = field(default_factory=SensorNoise)
    seed: int = 1

    def __post_init__(self) -> None:
        if not (self.first_instance >= 0 and self.first_instance + N_VEHICLES <= 40):
            raise ValueError(f"first_instance: must be in 0..{40 - N_VEHICLES}, got {self.first_instance!r}")
        if not (math.isfinite(self.speed) and self.speed >= 0):
            raise ValueError(f"speed: must be >= 0 (0 = as fast as PX4 answers), got {self.speed!r}")
        if not (0 <= self.busy_poll_us <= 100_000):
            raise ValueError(f"busy_poll_us: must be in 0..100000, got {self.busy_poll_us!r}")
        if not (math.isfinite(self.swing_rate_hz) and self.swing_rate_hz > 0):
            raise ValueError(f"swing_rate_hz: must be positive, got {self.swing_rate_hz!r}")

    @property
    def sim_ports(self) -> list[int]:
        return [SIM_PORT_BASE + self.first_instance + i for i in range(N_VEHICLES)]

    @property
    def resolved_swing_target(self) -> tuple[str, int]:
        return self.swing_target or ("127.0.0.1", PAYLOAD_PORT_BASE + self.first_instance)


class _Px4Link:
    """One PX4 instance's simulator connection: we listen, PX4 connects."""

    def __init__(self, index: int, instance: int, port: int) -> None:
        self.index = index
        self.instance = instance
        self.port = port
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.listener.bind(("127.0.0.1", port))
        except OSError as exc:
            self.listener.close()
            raise SimulatorError(f"TCP 127.0.0.1:{port} (PX4 instance {instance}): cannot listen: "
                                 f"{exc.strerror or exc}") from None  # fmt: skip
        self.listener.listen(1)
        self.conn: socket.socket | None = None
        self.mav = mavlink2.MAVLink(None, srcSystem=instance + 1, srcComponent=mavlink2.MAV_COMP_ID_AUTOPILOT1)
        self.mav.robust_parsing = True
        self.controls = np.zeros(4)
        self.armed = False
        self.answered = False
        self.answers = 0
        self.lost: str | None = None

    @property
    def name(self) -> str:
        return f"PX4 instance {self.instance} (TCP {self.port})"

    def accept(self, timeout_s: float, stopped: Callable[[], bool]) -> bool:
        """Wait for PX4 to connect; False if ``stopped()`` became true first."""
        self.listener.settimeout(0.2)  # short waits, so that a stop request is seen
        deadline = time.monotonic() + timeout_s
        while True:
            if stopped():
                return False
            try:
                conn, _ = self.listener.accept()
                break
            except TimeoutError:
                if time.monotonic() > deadline:
                    raise SimulatorError(f"{self.name}: PX4 did not connect within {timeout_s:g} s") from None
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(5.0)
        self.conn = conn
        return True

    def send(self, msg: Any) -> None:
        self.send_bytes(msg.pack(self.mav))

    def send_bytes(self, data: bytes) -> None:
        """Frames already packed with this link's ``mav`` (its sequence numbers), in one write."""
        if self.conn is None or self.lost:
            return
        try:
            self.conn.sendall(data)
        except OSError as exc:
            self._lose(f"send failed: {exc.strerror or exc}")

    def pump(self) -> None:
        """Read what has arrived (the socket is readable) and take in its HIL_ACTUATOR_CONTROLS."""
        assert self.conn is not None
        try:
            data = self.conn.recv(65536)
        except OSError as exc:
            self._lose(f"connection error: {exc.strerror or exc}")
            return
        if not data:
            self._lose("PX4 closed the connection")
            return
        for m in self.mav.parse_buffer(data) or []:
            if m.get_msgId() == mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS:
                self.armed = bool(m.mode & ARMED_FLAG)
                self.controls = np.array(m.controls[:4], dtype=np.float64) if self.armed else np.zeros(4)
                self.answered = True
                self.answers += 1

    def _lose(self, why: str) -> None:
        if self.lost is None:
            self.lost = why
            self.controls = np.zeros(4)
            self.armed = False
            log.error("%s: simulator connection lost: %s; its motors stop", self.name, why)

    def close(self) -> None:
        for s in (self.conn, self.listener):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()


class _SwingSensor:
    """The payload-swing sensor of docs/interfaces.md: DEBUG_FLOAT_ARRAY "SWING" + a 1 Hz HEARTBEAT over UDP, as
    component 25 of vehicle 0's system, stamped in PX4's time base (HIL_SENSOR's time_usec is PX4's clock)."""

    def __init__(self, sysid: int, target: tuple[str, int]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.target = target
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=px4.SWING_COMPONENT_ID)
        self.mav.robust_parsing = True
        self.seq = 0
        self.sent = 0

    def _send(self, msg: Any) -> None:
        try:
            self.sock.sendto(msg.pack(self.mav), self.target)
            self.sent += 1
        except OSError:
            pass  # nobody listening yet (PX4 booting): a sensor keeps sampling

    def heartbeat(self) -> None:
        self._send(self.mav.heartbeat_encode(mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID,
                                             0, 0, mavlink2.MAV_STATE_ACTIVE))  # fmt: skip

    def sample(self, t_usec: int, theta: tuple[float, float, float], theta_dot: tuple[float, float, float],
               taut: bool | None = None) -> None:  # fmt: skip
        est = px4.SwingEstimate(time_usec=t_usec, theta=theta, theta_dot=theta_dot, seq=self.seq,
                                flags=px4.swing_flags(taut))  # fmt: skip
        self.seq += 1
        self._send(self.mav.debug_float_array_encode(*px4.encode_swing(est)))

    def drain(self) -> None:
        """Read what PX4 sends back on its payload link; answer commands addressed to the sensor UNSUPPORTED."""
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError, OSError):
                return
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() in ("COMMAND_LONG", "COMMAND_INT") and m.target_component == px4.SWING_COMPONENT_ID:
                    ack = self.mav.command_ack_encode(m.command, mavlink2.MAV_RESULT_UNSUPPORTED)
                    with contextlib.suppress(OSError):
                        self.sock.sendto(ack.pack(self.mav), addr)

    def close(self) -> None:
        self.sock.close()


class Px4Simulator:
    """The world plus one TCP server per PX4 instance; ``run()`` until stopped or every PX4 is gone."""

    def __init__(self, world: World3d, settings: SimSettings) -> None:
        self.world = world
        self.settings = settings
        substeps = settings.sensor_period_us * 1e-6 / world.params.timestep_s
        if abs(substeps - round(substeps)) > 1e-9 or round(substeps) < 1:
            raise ValueError("sensor period must be a whole number of physics steps")
        self.substeps = round(substeps)
        self.links: list[_Px4Link] = []
        try:
            for i, port in enumerate(settings.sim_ports):
                self.links.append(_Px4Link(i, settings.first_instance + i, port))
        except BaseException:
            self.close()
            raise
        self.swing = (
            _SwingSensor(settings.first_instance + 1, settings.resolved_swing_target)
            if settings.swing_enabled
            else None
        )
        self.rng = np.random.default_rng(settings.seed)
        self.t_usec = settings.sensor_period_us  # PX4's clock starts at the first HIL_SENSOR's time
        self.stop_requested = False
        self.lockstep_steps = 0
        self._truth: TextIO | None = None
        self.wall_lockstep_s = 0.0
        self.sim_lockstep_s = 0.0
        self.times = LoopTimes()

    # --- lifecycle ----------------------------------------------------------------------------------------

    def connect(self) -> bool:
        """Accept every PX4 (they connect once started; the listening sockets exist from construction). False if
        a stop was requested first."""
        deadline = time.monotonic() + self.settings.connect_timeout_s
        for link in self.links:
            if not link.accept(max(0.1, deadline - time.monotonic()), lambda: self.stop_requested):
                return False
            log.info("%s connected", link.name)
        return True

    def close(self) -> None:
        for link in self.links:
            link.close()
        if getattr(self, "swing", None) is not None:
            self.swing.close()  # type: ignore[union-attr]
        if self._truth is not None:
            self._truth.close()
            self._truth = None

    # --- the loop -----------------------------------------------------------------------------------------

    def run(self, max_sim_s: float | None = None) -> int:
        """Connect, then step in lockstep until ``stop_requested``, ``max_sim_s`` of PX4 time, or every PX4 is
        lost. Returns the number of PX4 connections lost."""
        if not self.connect():
            return 0
        s = self.settings
        if s.truth_log is not None:
            # line-buffered: a killed plant leaves whole lines only
            self._truth = open(s.truth_log, "w", encoding="utf-8", buffering=1)  # noqa: SIM115 (closed by close())
            self._truth.write(",".join(TRUTH_COLUMNS) + "\n")
        wall0 = time.monotonic()
        sim0 = self.t_usec
        paced_real_time = True  # until every PX4 has answered once
        step = 0
        swing_every = max(1, round(1e6 / s.swing_rate_hz / s.sensor_period_us))
        while not self.stop_requested:
            live = [x for x in self.links if x.lost is None]
            if not live:
                break
            if max_sim_s is not None and self.t_usec * 1e-6 > max_sim_s:
                break
            t0 = time.monotonic()
            self._send_sensors(step, live)
            if self.swing is not None:
                if step % swing_every == 0:
                    self._sample_swing()
                if self.t_usec % s.heartbeat_period_us < s.sensor_period_us:
                    self.swing.heartbeat()
                self.swing.drain()
            t1 = time.monotonic()
            self._wait_answers(live)
            t2 = time.monotonic()
            if paced_real_time and all(x.answers > 0 or x.lost for x in self.links):
                paced_real_time = False
                wall0, sim0 = t2, self.t_usec
                log.info("every PX4 answers: lockstep at %s", f"{s.speed:g}x real time" if s.speed else "full speed")
            for x in self.links:
                self.world.set_motor_commands(x.index, x.controls)
            self.world.step(self.substeps)
            self.t_usec += s.sensor_period_us
            step += 1
            t3 = time.monotonic()
            if self._truth is not None and self.t_usec % s.truth_period_us < s.sensor_period_us:
                self._log_truth()
            t4 = time.monotonic()
            speed = 1.0 if paced_real_time else s.speed
            if speed > 0:
                ahead = (self.t_usec - sim0) * 1e-6 / speed - (t4 - wall0)
                if ahead > 0:
                    time.sleep(ahead)
            if not paced_real_time:
                t5 = time.monotonic()
                self.wall_lockstep_s = t5 - wall0
                self.sim_lockstep_s = (self.t_usec - sim0) * 1e-6
                lt = self.times
                lt.steps += 1
                lt.sensors_s += t1 - t0
                lt.answers_s += t2 - t1
                lt.physics_s += t3 - t2
                lt.log_s += t4 - t3
                lt.pace_s += t5 - t4
        return sum(1 for x in self.links if x.lost)

    def _sample_swing(self) -> None:
        """One swing sample, gated on both cables being taut (``World3d.swing_sensed``, docs/plant3d.md)."""
        assert self.swing is not None
        sw = self.world.swing_sensed()
        taut = self.world.cable_taut(0) and self.world.cable_taut(1)
        self.swing.sample(self.t_usec, sw.theta_rad, sw.theta_dot_rad_s, taut)

    def _send_sensors(self, step: int, live: list[_Px4Link]) -> None:
        """Every live PX4's messages of this instant, all built first and then sent back to back: a send wakes
        that PX4's (real-time) threads, which would otherwise hold up building the next vehicle's."""
        s, t = self.settings, self.t_usec
        batches = []
        for x in live:
            v = self.world.vehicle(x.index)
            flying = bool(np.any(self.world.omega[x.index] > 1.0))
            msgs = [x.mav.hil_sensor_encode(**sensors.hil_sensor(t, v, flying, s.home, s.noise, self.rng))]
            if t % s.gps_period_us < s.sensor_period_us:
                msgs.append(x.mav.hil_gps_encode(**sensors.hil_gps(t, v, s.home, s.noise, self.rng)))
            if s.state_period_us and t % s.state_period_us < s.sensor_period_us:
                msgs.append(x.mav.hil_state_quaternion_encode(**sensors.hil_state_quaternion(t, v, s.home)))
            if t % s.heartbeat_period_us < s.sensor_period_us:
                msgs.append(x.mav.heartbeat_encode(mavlink2.MAV_TYPE_GENERIC, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0))
            batches.append((x, b"".join(m.pack(x.mav) for m in msgs)))
        for x, data in batches:
            x.answered = False
            x.send_bytes(data)

    def _wait_answers(self, live: list[_Px4Link]) -> None:
        """Read every PX4; block until each that has answered before answers this HIL_SENSOR too."""
        deadline = time.monotonic() + self.settings.answer_timeout_s
        while True:
            waiting = [x for x in live if x.lost is None and x.answers > 0 and not x.answered]
            socks = [x.conn for x in live if x.lost is None and x.conn is not None]
            if not socks:
                return
            if waiting:
                busy_s = self.settings.busy_poll_us * 1e-6
                readable = wait_readable(socks, max(0.0, deadline - time.monotonic()), busy_s)
            else:
                readable, _, _ = select.select(socks, [], [], 0.0)
            for x in live:
                if x.conn in readable:
                    x.pump()
            if not waiting:
                if not readable:
                    return
                continue
            if not readable and time.monotonic() >= deadline:
                for x in waiting:
                    x._lose(f"no HIL_ACTUATOR_CONTROLS for {self.settings.answer_timeout_s:g} s")
                return

    def _log_truth(self) -> None:
        assert self._truth is not None
        self._truth.write(format_row(truth_row(self.world, [x.armed for x in self.links])))


def describe(sim: Px4Simulator, out: TextIO = sys.stderr) -> None:
    """One line on how the run went (lockstep rate, answers, losses)."""
    s = sim
    rate = s.sim_lockstep_s / s.wall_lockstep_s if s.wall_lockstep_s > 0 else float("nan")
    lost = "; ".join(f"{x.name}: {x.lost}" for x in s.links if x.lost) or "none"
    print(f"px4_sim: {s.t_usec * 1e-6:.2f} s of PX4 time, lockstep {rate:.2f} sim-s per wall-s, answers "
          f"{[x.answers for x in s.links]}, slack events {s.world.slack_events}, lost: {lost}", file=out)  # fmt: skip
    print(f"px4_sim: lockstep {s.times.summary()}", file=out)
