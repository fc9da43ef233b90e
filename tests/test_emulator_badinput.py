"""Hostile and broken input: random bytes, truncated frames, bad CRCs, unknown ids, NaN/inf/out-of-range
setpoints and command parameters. The emulator must keep running at its rate, count and log what it
dropped, leave its state (and the physics) unchanged, and never let a NaN into the plant."""

from __future__ import annotations

import math
import random
import time
from collections.abc import Iterator

import numpy as np
import pytest
from emulator_fixtures import Emulator, rate_hz, start_emulator
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from mavlift.link.px4 import Cmd, Px4Mode, Result
from sim_plant import wire

pytestmark = pytest.mark.integration

SPEED = 4.0
LEVEL = [1.0, 0.0, 0.0, 0.0]


@pytest.fixture(scope="module")
def emu(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Emulator]:
    extra = "[autopilot.params]\nCOM_DISARM_PRFLT = 30.0\n"
    e = start_emulator(tmp_path_factory.mktemp("bad"), clock=SPEED, extra=extra)
    e.connect()
    yield e
    code, _ = e.stop()
    assert code == 0, e.stderr()


def _rx(emu: Emulator, i: int = 0) -> dict:
    return next(lk["rx"] for lk in emu.stats()["links"] if lk["vehicle"] == i and lk["kind"] == "api")


def _frame(name: str, *fields: object, sysid: int = 245, compid: int = 190, seq: int = 0) -> bytes:
    s = wire.spec(name)
    return wire.frame(s, s.pack(*fields), seq, sysid, compid)


def test_garbage_is_counted_and_changes_nothing(emu: Emulator) -> None:
    c = emu.clients[0]
    before = _rx(emu)
    state0 = emu.state()
    rng = random.Random(7)
    good = _frame("HEARTBEAT", 6, 8, 0, 0, 4, 3)
    bad_crc = bytearray(_frame("COMMAND_LONG", 1, 1, Cmd.COMPONENT_ARM_DISARM, 0, 1.0, 0, 0, 0, 0, 0, 0))
    bad_crc[-1] ^= 0x5A
    unknown = bytes((0xFD, 3, 0, 0, 0, 245, 190, 0x10, 0x27, 0x00, 9, 9, 9, 0, 0))  # msg id 10000
    arm = _frame("COMMAND_LONG", 1, 1, Cmd.COMPONENT_ARM_DISARM, 0, 1.0, 0, 0, 0, 0, 0, 0)
    t_wall, t_emu = time.monotonic(), c.newest_ms
    for k in range(60):
        c.send_raw(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300))))
        c.send_raw(arm[: rng.randrange(1, len(arm) - 1)])  # truncated: the arm must not happen
        c.send_raw(bytes(bad_crc))  # an arm with a bad CRC must not happen either
        c.send_raw(unknown + good)
        if k % 10 == 0:
            c.send_raw(b"\xfd" * 2000)  # a datagram of magic bytes
            c.send_raw(b"")
        c.pump(0.0)
    got = c.drain(0.5)
    after = _rx(emu)
    assert after["truncated"] - before["truncated"] >= 60
    assert after["bad_crc"] - before["bad_crc"] >= 60
    assert after["unknown_msgid"] - before["unknown_msgid"] >= 60
    assert after["garbage_bytes"] - before["garbage_bytes"] > 1000
    assert after["frames_ok"] - before["frames_ok"] >= 60  # the good frames after the junk still count
    # Still running at its rate, in emulator time and against the wall clock.
    assert rate_hz([m for m in got if m.get_type() == "ATTITUDE"]) == pytest.approx(100.0, rel=0.03)
    speed = (c.newest_ms - t_emu) / 1e3 / (time.monotonic() - t_wall)
    assert speed > 0.7 * SPEED
    # Nothing happened to the vehicles or the physics.
    state1 = emu.state()
    assert [v["armed"] for v in state1["vehicles"]] == [False, False]
    assert state1["q"] == state0["q"] and state1["q_dot"] == state0["q_dot"]
    assert not [m for m in got if m.get_type() == "COMMAND_ACK"]
    assert "dropped input" in emu.stderr()  # and it said so (rate-limited)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(payload=st.binary(min_size=0, max_size=120), msg_id=st.sampled_from([76, 75, 82, 84, 23, 20, 21, 43, 11, 111]))
def test_well_framed_random_payloads_never_crash_or_reach_the_physics_as_nan(emu: Emulator, payload: bytes,
                                                                               msg_id: int) -> None:  # fmt: skip
    """Valid CRCs around random payloads of the messages the emulator acts on (commands, setpoints,
    params, missions, SET_MODE, TIMESYNC): whatever they decode to, the emulator survives and the plant
    stays finite."""
    cls = mavlink.mavlink_map[msg_id]
    s = wire.MessageSpec(cls)
    body = payload[: cls.unpacker.size].rstrip(b"\x00") or b"\x00"
    emu.clients[0].send_raw(wire.frame(s, body, 0, 245, 190))


def test_after_the_fuzz_the_emulator_is_alive_and_the_plant_finite(emu: Emulator) -> None:
    # Runs after the property test above (file order): whatever it sent, nothing broke.
    st_ = emu.state()
    assert all(math.isfinite(v) for v in st_["q"] + st_["q_dot"])
    assert emu.stats()["counters"].get("plant_rejected", 0) == 0  # every bad value stopped before the plant
    c = emu.clients[0]
    # Put vehicle 0 back to rest whatever the fuzz commanded (it may have armed it, even taken off).
    c.command_ack(1, Cmd.COMPONENT_ARM_DISARM, 0.0, 21196.0)
    c.command_ack(1, Cmd.DO_SET_MODE, 1, 4, 3)
    assert c.command_ack(1, Cmd.REQUEST_MESSAGE, 148).result == Result.ACCEPTED


BAD_COMMANDS = [
    (Cmd.COMPONENT_ARM_DISARM, (math.nan,), Result.UNSUPPORTED),
    (Cmd.COMPONENT_ARM_DISARM, (math.inf,), Result.UNSUPPORTED),
    (Cmd.COMPONENT_ARM_DISARM, (3.0,), Result.UNSUPPORTED),
    (Cmd.DO_SET_MODE, (1, math.nan, 0), Result.DENIED),
    (Cmd.DO_SET_MODE, (math.inf, 4, 3), Result.DENIED),
    (Cmd.NAV_TAKEOFF, (math.nan,) * 6 + (math.inf,), Result.DENIED),
    (Cmd.NAV_TAKEOFF, (math.nan,) * 6 + (-1e9,), Result.DENIED),  # an altitude AMSL below the ground
    (Cmd.REQUEST_MESSAGE, (math.nan,), Result.DENIED),
    (Cmd.REQUEST_MESSAGE, (1.5,), Result.DENIED),
    (Cmd.SET_MESSAGE_INTERVAL, (30, math.inf), Result.DENIED),
    (Cmd.SET_MESSAGE_INTERVAL, (30, -5.0), Result.DENIED),
    (Cmd.SET_MESSAGE_INTERVAL, (math.nan, 1e5), Result.DENIED),
]


def test_nan_inf_and_out_of_range_command_params_are_refused(emu: Emulator) -> None:
    c = emu.clients[1]
    q0 = emu.state()["q"]
    for cmd, params, expected in BAD_COMMANDS:
        ack = c.command_ack(2, cmd, *params)
        assert ack is not None and ack.result == expected, (cmd, params, ack)
    v = emu.state()["vehicles"][1]
    assert not v["armed"] and v["mode"] == "AUTO.LOITER" and emu.state()["q"] == q0
    att = [m for m in c.drain(0.3) if m.get_type() == "ATTITUDE"]
    assert rate_hz(att) == pytest.approx(100.0, rel=0.03)  # SET_MESSAGE_INTERVAL refusals changed nothing


def test_bad_setpoints_are_dropped_and_do_not_count_as_proof_of_life(emu: Emulator) -> None:
    c = emu.clients[1]
    for _ in range(5):
        c.pump(0.01)
        c.attitude_setpoint(2, LEVEL, 0.3)
    assert c.command_ack(2, Cmd.COMPONENT_ARM_DISARM, 1.0).result == Result.ACCEPTED
    assert c.command_ack(2, Cmd.DO_SET_MODE, 129, 6, 0).result == Result.ACCEPTED
    c.attitude_setpoint(2, LEVEL, 0.3)
    c.drain(0.05)
    v = emu.state()["vehicles"][1]
    thrust0, phi0 = v["thrust_n"], v["phi_rad"]
    assert v["mode"] == "OFFBOARD" and thrust0 == pytest.approx(0.3 * 245.0)  # the valid setpoint flies
    accepted0 = emu.stats()["setpoints_accepted"][1]
    tilted = [math.cos(0.2), 0.0, math.sin(0.2), 0.0]
    bad = [
        ([math.nan, 0, 0, 0], 0.5, 7), ([math.inf, 0, 0, 0], 0.5, 7), (LEVEL, math.nan, 7), (LEVEL, math.inf, 7),
        (LEVEL, 1.5, 7), (LEVEL, -0.1, 7), ([2.0, 0.0, 0.0, 0.0], 0.5, 7), (tilted, 0.9, 7 | 64),
        (tilted, 0.9, 128), (tilted, 0.9, 128 | 3),
    ]  # fmt: skip
    for q, thrust, mask in bad:
        c.attitude_setpoint(2, q, thrust, mask=mask)
    nan = math.nan
    for frame, mask, pos, vel in [
        (mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, (nan, 0.0, -1.0), (0.0, 0.0, 0.0)),
        (mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, (1e9, 0.0, -1.0), (0.0, 0.0, 0.0)),
        (mavlink.MAV_FRAME_LOCAL_NED, 0b110111000111, (0.0, 0.0, 0.0), (math.inf, 0.0, 0.0)),
        (mavlink.MAV_FRAME_GLOBAL, 0b110111111000, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0)),
        (mavlink.MAV_FRAME_LOCAL_NED, 0b110000111111, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),  # acceleration only
    ]:
        c.send(mavlink.MAVLink_set_position_target_local_ned_message(c.newest_ms, 2, 1, frame, mask, *pos, *vel,
                                                                     0.0, 0.0, 0.0, 0.0, 0.0))  # fmt: skip
    c.drain(0.05)
    st_ = emu.state()
    v = st_["vehicles"][1]
    assert (v["thrust_n"], v["phi_rad"]) == (thrust0, phi0)  # nothing reached the plant
    assert all(math.isfinite(x) for x in st_["q"] + st_["q_dot"])
    stats = emu.stats()
    assert stats["setpoints_accepted"][1] == accepted0
    drops = stats["setpoint_drops"][1]
    assert drops.get("non-finite attitude or thrust", 0) >= 4
    assert drops.get("thrust outside 0..1", 0) >= 2 and drops.get("quaternion not unit norm", 0) >= 1
    assert drops.get("no thrust (PX4 PR #27627)", 0) >= 1 and drops.get("body-rate setpoints unsupported", 0) >= 1
    assert drops.get("position non-finite or out of range", 0) >= 2
    assert drops.get("coordinate frame unsupported", 0) >= 1
    # Only bad setpoints now: they are no proof of life, so the offboard-loss failsafe comes.
    end = time.monotonic() + 1.5 / SPEED * 1.5
    while time.monotonic() < end:
        c.attitude_setpoint(2, LEVEL, math.nan)
        c.pump(0.01)
    hb = c.wait("HEARTBEAT", lambda m: m.get_srcComponent() == 1 and m.custom_mode != Px4Mode.OFFBOARD.custom_mode)
    assert hb is not None and hb.custom_mode == Px4Mode.POSCTL.custom_mode
    assert c.command_ack(2, Cmd.COMPONENT_ARM_DISARM, 0.0, 21196.0).result == Result.ACCEPTED
    assert np.isfinite(emu.state()["q"]).all()
