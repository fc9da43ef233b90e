"""MAVLink 2 signing end to end, real processes over loopback UDP: the emulator with a key per vehicle
against pymavlink clients (with the right key, none, the wrong one, a replayer), MAVSDK (which cannot sign),
and the bridge flying a whole mission signed (``mavlift mission run --emulator``)."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from emulator_fixtures import SCENARIO, Client, Emulator, free_udp_port, start_emulator
from pymavlink.dialects.v20 import common as mavlink

from mavlift.link.px4 import Cmd, Result
from mavlift.link.signing import new_key, wall_clock, write_key_file

pytestmark = pytest.mark.integration

N = 20  # commands and setpoints each hostile client sends
KILL = 21196.0  # ARM_DISARM param2 magic: forced disarm, even in the air


def _keys(tmp: Path) -> tuple[Path, Path, bytes, bytes]:
    k1, k2 = new_key(), new_key()
    write_key_file(tmp / "uav1.key", k1)
    write_key_file(tmp / "uav2.key", k2)
    return tmp / "uav1.key", tmp / "uav2.key", k1, k2


def _sign(c: Client, key: bytes, link_id: int = 0) -> None:
    """Make a fixture client sign with pymavlink's own signing (an implementation independent of ours)."""
    s = c.mav.signing
    s.secret_key = key
    s.sign_outgoing = True
    s.link_id = link_id
    s.timestamp = wall_clock()()


def _intruder(emu: Emulator, key: bytes | None) -> Client:
    """A second client speaking to vehicle 0's API port as the same GCS identity (sysid 245, compid 190)."""
    c = Client()
    c.peer = ("127.0.0.1", emu.api_ports[0])
    if key is not None:
        _sign(c, key)
    emu.extra_clients.append(c)
    return c


def _signing(emu: Emulator, i: int = 0) -> dict:
    return emu.stats()["signing"][i]


def _arm_msg() -> mavlink.MAVLink_command_long_message:
    return mavlink.MAVLink_command_long_message(1, 1, Cmd.COMPONENT_ARM_DISARM, 0, 1.0, 0, 0, 0, 0, 0, 0)


def _hostile_burst(c: Client, level_thrust: float) -> None:
    for _ in range(N):
        c.send(_arm_msg())
        c.attitude_setpoint(1, [1.0, 0.0, 0.0, 0.0], level_thrust, stamp_ms=10**9)


@pytest.fixture
def signed_emu(tmp_path: Path) -> Iterator[tuple[Emulator, bytes, bytes]]:
    p1, p2, k1, k2 = _keys(tmp_path)
    extra = f'[autopilot.params]\nCOM_DISARM_PRFLT = 30.0\n\n[signing]\nkey_file = ["{p1}", "{p2}"]\n'
    emu = start_emulator(tmp_path, clock=4.0, extra=extra)
    try:
        assert all("signing on" in ln for ln in emu.lines if ln.startswith("vehicle"))
        yield emu, k1, k2
    finally:
        code, _ = emu.stop()
        assert code == 0, emu.stderr()


def test_only_correctly_signed_fresh_input_moves_a_signing_vehicle(signed_emu: tuple[Emulator, bytes, bytes]) -> None:
    emu, k1, k2 = signed_emu
    gcs = emu.clients[0]
    _sign(gcs, k1)  # pymavlink now also checks every frame the emulator sends against k1
    gcs.wait_connected()
    gcs.drain(0.3)
    assert gcs.mav.signing.goodsig_count > 20 and gcs.mav.signing.badsig_count == 0, "the vehicle signs with k1"
    # Talk first: like PX4, the link answers the first peer it hears from, signed or not (docs/signing.md).
    assert gcs.command_ack(1, Cmd.REQUEST_MESSAGE, 148).result == Result.ACCEPTED

    # No key, and the other vehicle's key: N arm commands and N setpoints each, all refused and counted.
    unsigned, wrong = _intruder(emu, None), _intruder(emu, k2)
    _hostile_burst(unsigned, 0.9)
    _hostile_burst(wrong, 0.9)
    got = gcs.drain(0.5)
    sg = _signing(emu)
    assert sg["rejected_unsigned"] == 2 * N and sg["rejected_bad_signature"] == 2 * N, sg
    st = emu.stats()
    assert st["setpoints_accepted"][0] == 0 and st["counters"].get("setpoints", 0) == 0
    assert set(st["counters"]) & {"ack_accepted", "ack_denied"} == {"ack_accepted"}
    assert st["counters"]["ack_accepted"] == 1, "only the signed REQUEST_MESSAGE reached the commander"
    assert not emu.state()["vehicles"][0]["armed"]
    assert not [m for m in got if m.get_type() == "COMMAND_ACK"]
    texts = [m.text for m in got if m.get_type() == "STATUSTEXT"]
    assert any(t.startswith("Signing: refused") for t in texts), texts

    # The right key arms; the captured signed arm command, replayed after a disarm, does nothing.
    arm_frame = _arm_msg().pack(gcs.mav)
    gcs.take("COMMAND_ACK")
    gcs.send_raw(arm_frame)
    ack = gcs.wait("COMMAND_ACK", lambda m: m.command == Cmd.COMPONENT_ARM_DISARM)
    assert ack is not None and ack.result == Result.ACCEPTED and emu.state()["vehicles"][0]["armed"]
    assert gcs.command_ack(1, Cmd.COMPONENT_ARM_DISARM, 0.0).result == Result.ACCEPTED
    assert not emu.state()["vehicles"][0]["armed"]
    unsigned.send_raw(arm_frame)  # from another socket too: the stream is (link_id, sysid, compid)
    gcs.send_raw(arm_frame)
    assert gcs.wait("COMMAND_ACK", timeout=0.5) is None
    assert not emu.state()["vehicles"][0]["armed"]
    assert _signing(emu)["rejected_replay"] == 2

    # Armed and fed by the signed client, a flood of valid unsigned kills and zero-thrust setpoints for the
    # same sysid from the same GCS identity changes nothing; every one is counted.
    assert gcs.command_ack(1, Cmd.COMPONENT_ARM_DISARM, 1.0).result == Result.ACCEPTED
    before = emu.stats()
    signed_sp = 0
    for _ in range(10):
        gcs.attitude_setpoint(1, [1.0, 0.0, 0.0, 0.0], 0.3)
        signed_sp += 1
        for _ in range(10):
            unsigned.attitude_setpoint(1, [1.0, 0.0, 0.0, 0.0], 0.0, stamp_ms=10**9)
        unsigned.command(1, Cmd.COMPONENT_ARM_DISARM, 0.0, KILL)
        gcs.pump(0.01)
    gcs.drain(0.3)
    after = emu.stats()
    flood = 10 * 10 + 10
    assert after["signing"][0]["rejected_unsigned"] - before["signing"][0]["rejected_unsigned"] == flood
    assert after["setpoints_accepted"][0] - before["setpoints_accepted"][0] == signed_sp
    assert emu.state()["vehicles"][0]["armed"], "the unsigned kill commands did not disarm it"
    gcs.command_ack(1, Cmd.COMPONENT_ARM_DISARM, 0.0)


def test_setup_signing_provisions_a_key_at_run_time(tmp_path: Path) -> None:
    # No key file: signing is off (PX4's default) until SETUP_SIGNING sets a key, then on; a signed
    # all-zero SETUP_SIGNING turns it off again.
    emu = start_emulator(tmp_path, clock=4.0)
    try:
        gcs = emu.clients[0]
        gcs.wait_connected()
        assert not _signing(emu)["enabled"]
        key = new_key()
        assert gcs.command_ack(1, Cmd.COMPONENT_ARM_DISARM, 1.0).result == Result.ACCEPTED
        gcs.send(mavlink.MAVLink_setup_signing_message(1, 1, list(key), 0))
        assert gcs.wait("STATUSTEXT", lambda m: "rejected: vehicle armed" in m.text) is not None
        assert not _signing(emu)["enabled"], "PX4 refuses key changes while armed"
        assert gcs.command_ack(1, Cmd.COMPONENT_ARM_DISARM, 0.0).result == Result.ACCEPTED
        ts = wall_clock()()
        gcs.send(mavlink.MAVLink_setup_signing_message(1, 1, list(key), ts))
        assert gcs.wait("STATUSTEXT", lambda m: "key set" in m.text) is not None
        sg = _signing(emu)
        assert sg["enabled"] and sg["key_source"] == "SETUP_SIGNING" and not _signing(emu, 1)["enabled"]
        assert gcs.command_ack(1, Cmd.REQUEST_MESSAGE, 148, timeout=0.5) is None, "unsigned now refused"
        _sign(gcs, key)
        assert gcs.command_ack(1, Cmd.REQUEST_MESSAGE, 148).result == Result.ACCEPTED
        gcs.send(mavlink.MAVLink_setup_signing_message(1, 1, [0] * 32, 0))
        gcs.mav.signing.sign_outgoing = False
        gcs.mav.signing.secret_key = None  # what the vehicle sends next is unsigned
        assert gcs.wait("STATUSTEXT", lambda m: "disabled" in m.text) is not None
        assert gcs.command_ack(1, Cmd.REQUEST_MESSAGE, 148).result == Result.ACCEPTED
    finally:
        code, _ = emu.stop()
        assert code == 0, emu.stderr()


@pytest.mark.mavsdk
def test_mavsdk_reads_a_signing_vehicle_but_cannot_arm_it(tmp_path: Path) -> None:
    mavsdk = pytest.importorskip("mavsdk")
    from mavsdk.plugins.action import Action, ActionError
    from mavsdk.plugins.telemetry import Telemetry

    p1, p2, _, _ = _keys(tmp_path)
    ports = (free_udp_port(), free_udp_port())
    emu = start_emulator(tmp_path, clock=4.0, api_remote=ports, extra=f'[signing]\nkey_file = ["{p1}", "{p2}"]\n')
    sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
    try:
        assert sdk.add_any_connection(f"udpin://127.0.0.1:{ports[0]}") == 0
        system = sdk.first_autopilot(10.0)
        assert system is not None and system.get_system_id() == 1  # its unsigned HEARTBEAT is allowlisted
        tel = Telemetry(system)
        deadline = time.monotonic() + 30.0
        while not (tel.health_all_ok() and math.isfinite(tel.position_velocity_ned().position.down_m)):
            assert time.monotonic() < deadline, "MAVSDK reads the signed telemetry"
            time.sleep(0.05)
        with pytest.raises(ActionError):
            Action(system).arm()
        assert not emu.state()["vehicles"][0]["armed"]
        assert _signing(emu)["rejected_unsigned"] > 0
    finally:
        sdk.destroy()
        code, _ = emu.stop()
        assert code == 0, emu.stderr()


@pytest.mark.slow
def test_signed_mission_flies_and_no_key_reaches_the_run_folder(tmp_path: Path) -> None:
    _, _, k1, k2 = _keys(tmp_path)
    cfg = tmp_path / "signed.toml"
    cfg.write_text(SCENARIO.read_text() + '\n[[vehicle]]\nsigning_key_file = "uav1.key"\n\n'
                   '[[vehicle]]\nsigning_key_file = "uav2.key"\n')  # fmt: skip
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "mavlift", "mission", "run", str(cfg), "--emulator", "--out", str(out)],
                       capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    assert "COMPLETE" in r.stdout
    # Every frame in the tlog, both directions, is signed with its vehicle's key and verifies in pymavlink
    # (the bridge refuses unsigned telemetry and the emulator unsigned setpoints, so COMPLETE needed both).
    data = (out / "flight.tlog").read_bytes()
    rx = {1: mavlink.MAVLink(None), 2: mavlink.MAVLink(None)}
    for sysid, key in ((1, k1), (2, k2)):
        rx[sysid].signing.secret_key = key
    frames = signed = 0
    pos = 0
    while pos + 8 < len(data):
        start = pos + 8  # each tlog record: 8-byte timestamp, then one frame
        plen, flags = data[start + 1], data[start + 2]
        total = 12 + plen + (13 if flags & 1 else 0)
        frame = data[start : start + total]
        pos = start + total
        frames += 1
        if not flags & 1:
            continue
        signed += 1
        sysid = frame[5] if frame[5] in rx else None
        if sysid is None:  # the bridge's own frames: addressed to one vehicle, signed with its key
            ok = any(_verifies(frame, key) for key in (k1, k2))
        else:
            ok = _verifies(frame, k1 if sysid == 1 else k2)
        assert ok, f"frame {frames} does not verify"
    assert frames > 1000 and signed == frames, (signed, frames)
    # The keys appear nowhere in the run folder: not as hex, not as raw bytes (the path may).
    for f in out.rglob("*"):
        if f.is_file():
            blob = f.read_bytes()
            for key in (k1, k2):
                assert key.hex().encode() not in blob and key.hex().upper().encode() not in blob, f
                assert key not in blob, f
    assert "uav1.key" in (out / "summary.json").read_text()


def _verifies(frame: bytes, key: bytes) -> bool:
    m = mavlink.MAVLink(None)
    m.signing.secret_key = key
    try:
        m.decode(bytearray(frame))
    except mavlink.MAVError:
        return False
    return True
