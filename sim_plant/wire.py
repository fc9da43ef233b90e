"""The emulator's MAVLink wire: mavlift's fast codec (``mavlift.link.wire``) plus its SET_ATTITUDE_TARGET decoder.

The packer, framer, CRC and datagram decoder live in ``mavlift.link.wire`` so the bridge and the emulator run
one copy (the emulator may import mavlift; mavlift never imports sim_plant). What stays here is the
emulator's own side: decoding the SET_ATTITUDE_TARGET an offboard controller streams at every control step,
with the thrust_body extension that pymavlink's common.xml copy lacks.
"""

from __future__ import annotations

import struct
from typing import Any

from mavlift.link.wire import (
    DIALECT,
    HEADER_LEN_V1,
    HEADER_LEN_V2,
    IFLAG_SIGNED,
    MAGIC_V1,
    MAGIC_V2,
    MAX_DATAGRAM,
    SIGNATURE_LEN,
    MessageSpec,
    RxStats,
    crc16,
    frame,
    spec,
)
from mavlift.link.wire import Decoder as _WireDecoder

mavlink = DIALECT

__all__ = [
    "DIALECT", "HEADER_LEN_V1", "HEADER_LEN_V2", "IFLAG_SIGNED", "MAGIC_V1", "MAGIC_V2", "MAX_DATAGRAM",
    "SET_ATTITUDE_TARGET_EXT", "SIGNATURE_LEN", "AttitudeTargetMessage", "Decoder", "MessageSpec", "RxStats",
    "crc16", "frame", "spec",
]  # fmt: skip

_SAT_ID = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
_SAT_CRC_EXTRA = mavlink.MAVLink_set_attitude_target_message.crc_extra
#: SET_ATTITUDE_TARGET payload with the thrust_body[3] extension (newer than pymavlink's common.xml copy).
SET_ATTITUDE_TARGET_EXT = struct.Struct("<I4fffffBBB3f")


class AttitudeTargetMessage:
    """A decoded SET_ATTITUDE_TARGET, the message an offboard controller streams at every control step.

    Decoded here rather than by pymavlink (which costs ~30 us and drops the thrust_body extension): the
    fields a pymavlink message has plus ``thrust_body`` (3,), and the same get_type/get_src* accessors.
    """

    __slots__ = ("_src", "body_pitch_rate", "body_roll_rate", "body_yaw_rate", "q", "target_component",
                 "target_system", "thrust", "thrust_body", "time_boot_ms", "type_mask")  # fmt: skip

    def __init__(self, payload: bytes, src_system: int, src_component: int) -> None:
        n = SET_ATTITUDE_TARGET_EXT.size
        v = SET_ATTITUDE_TARGET_EXT.unpack(payload[:n].ljust(n, b"\x00"))  # MAVLink 2 trims trailing zeros
        self.time_boot_ms = v[0]
        self.q = (v[1], v[2], v[3], v[4])
        self.body_roll_rate, self.body_pitch_rate, self.body_yaw_rate, self.thrust = v[5], v[6], v[7], v[8]
        self.target_system, self.target_component, self.type_mask = v[9], v[10], v[11]
        self.thrust_body = (v[12], v[13], v[14])
        self._src = (src_system, src_component)

    def get_type(self) -> str:
        return "SET_ATTITUDE_TARGET"

    def get_srcSystem(self) -> int:
        return self._src[0]

    def get_srcComponent(self) -> int:
        return self._src[1]


def _decode_sat(
    payload: bytes, src_system: int, src_component: int, _seq: int, _msgbuf: bytes
) -> AttitudeTargetMessage:
    return AttitudeTargetMessage(payload, src_system, src_component)


_PYMAVLINK_SAT = mavlink.MAVLink_set_attitude_target_message


class Decoder(_WireDecoder):
    """Frames and decodes datagrams into pymavlink messages, SET_ATTITUDE_TARGET always as an
    ``AttitudeTargetMessage`` (with ``thrust_body``) whatever its framing."""

    def __init__(self) -> None:
        super().__init__(fast={_SAT_ID: (_SAT_CRC_EXTRA, _decode_sat)})

    def datagram(self, data: bytes) -> list[tuple[Any, bytes]]:
        out = super().datagram(data)
        for k, (msg, payload) in enumerate(out):
            if msg.__class__ is _PYMAVLINK_SAT:
                # MAVLink 1 framing (the fast path takes MAVLink 2 only: pymavlink's mavutil default). pymavlink's
                # object has no thrust_body; MAVLink 1 carries no extensions, and a missing extension reads as
                # zero (the MAVLink spec; PX4's receiver zero-fills the struct), so decode the raw payload here.
                out[k] = (AttitudeTargetMessage(payload, msg.get_srcSystem(), msg.get_srcComponent()), payload)
        return out
