"""Property tests of the bridge's receive path over real UDP: ``MavlinkLink.poll`` -> ``Vehicle.handle`` ->
``TelemetryCache.update``.

Properties: a broken frame never changes what the bridge knows of its vehicle (the cache, the link's reply
address) and is counted as bad; a valid frame from the vehicle whatever its payload never leaves a
non-finite number in the cache (NaN/inf positions, attitudes, homes and swing angles are refused).
"""

from __future__ import annotations

import math
import random
import socket
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mavlink_mutations import KINDS, KNOWN_IDS, frame_of, mutate, valid_garbage
from pymavlink.dialects.v20 import common as mavlink

from mavlift.backends.emulator_process import free_udp_port
from mavlift.link import px4, wire
from mavlift.link.transport import FAST_MESSAGES, MavlinkLink
from mavlift.offboard.vehicle import Vehicle

SETTINGS = settings(max_examples=max(200, settings().max_examples), deadline=None)
FAST_IDS = tuple(wire.spec(n).msg_id for n in FAST_MESSAGES)
SENTINEL_SYSID = 99  # a valid PING from this system closes every example: everything before it was read


@dataclass
class Rx:
    link: MavlinkLink
    vehicle: Vehicle
    sock: socket.socket  # the vehicle's socket (its autopilot, sysid 1)
    mav: Any

    def send(self, *datagrams: bytes) -> list[Any]:
        """Send the datagrams then a sentinel, and poll until the sentinel is in: all of them were handled."""
        dest = ("127.0.0.1", self.link.endpoint.port)
        for d in datagrams:
            self.sock.sendto(d, dest)
        self.sock.sendto(bytes(mavlink.MAVLink_ping_message(0, 0, 0, 0).pack(self.mav_sentinel)), dest)
        got: list[Any] = []
        for _ in range(200):
            self.link.wait_readable(0.05)
            for m in self.link.poll():
                if m.get_srcSystem() == SENTINEL_SYSID:
                    return got
                got.append(m)
                self.vehicle.handle(m, 1.0)
        raise AssertionError("the sentinel never arrived")

    @property
    def mav_sentinel(self) -> Any:
        return mavlink.MAVLink(None, srcSystem=SENTINEL_SYSID, srcComponent=1)


@pytest.fixture(scope="module")
def rx() -> Iterator[Rx]:
    link = MavlinkLink(f"udpin://127.0.0.1:{free_udp_port()}")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    r = Rx(link, Vehicle(0, 1, link), sock, mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    # A known state first, as a flying vehicle would have sent it.
    m = r.mav
    est = px4.SwingEstimate(time_usec=5_000_000, theta=(0.1, -0.1, 0.05), theta_dot=(0.0, 0.0, 0.0), seq=1)
    swing = mavlink.MAVLink(None, srcSystem=1, srcComponent=px4.SWING_COMPONENT_ID)
    r.send(
        *(
            bytes(x.pack(m))
            for x in (
                m.heartbeat_encode(2, 12, 157, 393216, 4),
                m.local_position_ned_encode(5000, 1.0, 2.0, -3.0, 0.1, 0.2, 0.3),
                m.attitude_quaternion_encode(5000, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                m.extended_sys_state_encode(0, 2),
                m.home_position_encode(0, 0, 0, 0.0, 0.0, 0.0, [1.0, 0, 0, 0], 0, 0, 0),
                m.gps_global_origin_encode(473977420, 85455940, 488000),
            )
        ),
        bytes(swing.debug_float_array_encode(*px4.encode_swing(est)).pack(swing)),
    )
    c = r.vehicle.cache
    assert c.heartbeat and c.local_position and c.attitude_q and c.swing and c.home_ned_m and c.global_origin
    yield r
    link.close()
    sock.close()


def _snapshot(r: Rx) -> tuple[Any, ...]:
    c = r.vehicle.cache
    # Every entry is replaced, never edited, by an update: identity says whether it changed.
    return (
        c.heartbeat,
        c.local_position,
        c.attitude_q,
        c.landed_state,
        c.swing,
        c.battery_remaining_pct,
        c.home_ned_m,
        c.global_origin,
        c.vehicle_time_s,
        c.rejected,
        len(c.statustext),
        r.vehicle.foreign,
        tuple(r.vehicle.acks.items()),
    )


@SETTINGS
@given(
    msg_id=st.one_of(st.sampled_from(FAST_IDS), st.sampled_from(KNOWN_IDS)),
    payload=st.binary(max_size=255),
    kinds=st.lists(st.sampled_from(KINDS), min_size=1, max_size=4),
    rng=st.randoms(use_true_random=False),
)
def test_broken_frames_change_nothing_the_bridge_knows(
    rx: Rx, msg_id: int, payload: bytes, kinds: list[str], rng: random.Random
) -> None:
    before = _snapshot(rx)
    bad0 = rx.link.stats.rx_bad + rx.link.stats.rx_unknown
    # Each datagram comes from the vehicle's own address and system: only its validity stands between it
    # and the cache (the reply address is the test above's).
    fr = frame_of(msg_id, payload, seq=rng.randrange(256), sysid=1, compid=rng.choice([1, px4.SWING_COMPONENT_ID]))
    datagrams = [mutate(fr, k, rng) for k in kinds]
    got = rx.send(*datagrams)
    assert got == [], got  # no message taken (a CRC-16 collision would show here; none among these examples)
    assert _snapshot(rx) == before
    # A frame whose id was changed to one the dialect lacks, length intact, is indistinguishable from a newer
    # message (its CRC cannot be checked without that id's CRC_EXTRA): it counts as unknown, not bad (issue 10.6).
    assert rx.link.stats.rx_bad + rx.link.stats.rx_unknown - bad0 >= len(kinds)


def test_a_junk_datagram_does_not_move_the_reply_address() -> None:
    # Regression: a udpin link answered whoever sent the last datagram, junk included, so one stray packet
    # redirected every setpoint away from the vehicle.
    with MavlinkLink(f"udpin://127.0.0.1:{free_udp_port()}") as link:
        vehicle, stranger = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
        for s in (vehicle, stranger):
            s.bind(("127.0.0.1", 0))
            s.settimeout(1.0)
        dest = ("127.0.0.1", link.endpoint.port)
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        vehicle.sendto(bytes(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav)), dest)
        good = bytes(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav))
        rng = random.Random(3)
        for k in KINDS:
            stranger.sendto(mutate(good, k, rng), dest)
        stranger.sendto(b"\x00" * 64, dest)
        while link.stats.rx_bad < len(KINDS) + 64 and link.wait_readable(0.5):
            link.poll()
        assert link.stats.rx_packets == 1 and link.stats.rx_bad >= len(KINDS) + 64  # all read, only one taken
        assert link.send(link.mav.ping_encode(1, 2, 1, 1))
        data = vehicle.recv(512)
        assert mavlink.MAVLink(None).parse_buffer(data)[0].get_type() == "PING"
        vehicle.close()
        stranger.close()


def _finite(x: Any) -> bool:
    if x is None:
        return True
    if isinstance(x, np.ndarray):
        return bool(np.isfinite(x).all())
    if isinstance(x, float):
        return math.isfinite(x)
    if isinstance(x, tuple | list):
        return all(_finite(v) for v in x)
    return True


_INT_RANGE = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}
_EXTREME = st.sampled_from([math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45, -0.0, 1e30])


def _field(t: str, n: int) -> st.SearchStrategy[Any]:
    if t == "char":
        return st.one_of(st.just(px4.SWING_ARRAY_NAME.encode()), st.binary(max_size=max(n, 1)))
    one: st.SearchStrategy[Any]
    if t in ("float", "double"):
        one = st.one_of(_EXTREME, st.floats(width=32 if t == "float" else 64))
    else:
        one = st.integers(*_INT_RANGE[t])
    return st.lists(one, min_size=n, max_size=n) if n else one


@st.composite
def fast_frames(draw: st.DrawFn) -> bytes:
    """A valid frame of a message the bridge reads, from its vehicle, every field drawn with extremes."""
    name = draw(st.sampled_from(FAST_MESSAGES))
    cls = mavlink.mavlink_map[wire.spec(name).msg_id]
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    vals = [draw(_field(t, lengths[f])) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)]
    if name == "DEBUG_FLOAT_ARRAY" and draw(st.booleans()):
        vals[2] = px4.SWING_ARRAY_ID  # a swing array with any data, flags and sequence
    comp = px4.SWING_COMPONENT_ID if name == "DEBUG_FLOAT_ARRAY" else 1
    s = wire.spec(name)
    return wire.frame(s, s.pack(*vals), 0, 1, comp)


@SETTINGS
@given(
    frame=st.one_of(
        fast_frames(),
        st.builds(
            lambda mid, rng, comp: valid_garbage(rng, mid, sysid=1, compid=comp),
            st.sampled_from(FAST_IDS),
            st.randoms(use_true_random=False),
            st.sampled_from([1, px4.SWING_COMPONENT_ID]),
        ),
    )
)
def test_valid_frames_with_any_payload_never_leave_a_non_finite_number(rx: Rx, frame: bytes) -> None:
    assert len(rx.send(frame)) == 1
    c = rx.vehicle.cache
    lp = c.local_position.value if c.local_position else None
    sw = c.swing.value if c.swing else None
    values = [
        lp.position_ned_m if lp else None,
        lp.velocity_ned_m_s if lp else None,
        c.attitude_q.value if c.attitude_q else None,
        c.home_ned_m.value if c.home_ned_m else None,
        c.global_origin.value if c.global_origin else None,
        sw.theta if sw else None,
        sw.theta_dot if sw else None,
        c.vehicle_time_s,
    ]
    assert all(_finite(v) for v in values), values
    assert c.attitude_q is None or abs(float(np.linalg.norm(c.attitude_q.value)) - 1.0) < 1e-9


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_a_nan_or_inf_position_is_refused_and_counted(rx: Rx, bad: float) -> None:
    m = rx.mav
    before = rx.vehicle.cache.local_position
    rejected = rx.vehicle.cache.rejected
    for k in range(6):
        vals = [1.0, 2.0, -3.0, 0.0, 0.0, 0.0]
        vals[k] = bad
        rx.send(bytes(m.local_position_ned_encode(9000 + k, *vals).pack(m)))
    rx.send(bytes(m.attitude_quaternion_encode(9100, bad, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(m)))
    assert rx.vehicle.cache.local_position is before
    assert rx.vehicle.cache.rejected == rejected + 7
