"""The emulated vehicle's MAVLink 2 signing, as PX4's ``MavlinkSignControl`` (PX4 PR #25284, docs
``mavlink/message_signing.md``): one key per vehicle, shared by its links, each link signing with its own
link_id (PX4: the instance number; here 0 for the API link, 1 for the GCS link).

- No key: nothing is signed, everything is accepted (PX4's default).
- A key (from the emulator config's ``[signing] key_file`` or from SETUP_SIGNING): every frame the vehicle
  sends is signed; frames it receives must be signed with that key and newer than their stream's last
  (``mavlift.link.signing``), except PX4's allowlist (HEARTBEAT, RADIO_STATUS, ADSB_VEHICLE, COLLISION).
- SETUP_SIGNING (#256) is accepted on any link, as current PX4: unsigned while no key is set, and (being
  off the allowlist) only signed with the current key once one is; an all-zero key and timestamp disables
  signing; it is refused while armed. A key set this way lives until the emulator exits (PX4 writes it to
  its SD card; the emulator never writes key files).

The signing math, the acceptance rules and the counters are mavlift's (``mavlift.link.signing``): this module
only holds the vehicle's state and its reports (STATUSTEXT the first time frames are refused, then at most
every ``REPORT_PERIOD_S`` while more are).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from mavlift.link.signing import Signing, SigningStats, wall_clock
from mavlift.link.wire import Decoder

#: Wall seconds between two STATUSTEXT reports of refused frames (while more keep being refused).
REPORT_PERIOD_S = 5.0


class VehicleSigning:
    """One vehicle's signing state: the active ``Signing`` (None = off), its counters, its links' decoders."""

    def __init__(self, key: bytes | None, now_wall: Callable[[], float]) -> None:
        self.stats = SigningStats()
        self.active: Signing | None = None
        self._decoders: list[Decoder] = []
        # One clock per vehicle for the whole run, so a key change never moves its timestamps backwards.
        self._clock = wall_clock()
        self._now = now_wall
        self._reported = 0
        self._report_at = -math.inf
        self.source = "none"
        self.key_changes = 0
        if key is not None:
            self.set_key(key, "config")

    def attach(self, decoder: Decoder) -> None:
        self._decoders.append(decoder)
        decoder.signing = self.active

    def set_key(self, key: bytes | None, source: str, initial_timestamp: int = 0) -> None:
        """Sign with ``key`` from now on (None: off). Raises ValueError, changing nothing, for a timestamp that
        does not fit the frame's 48-bit field (every frame sent afterwards would fail to pack)."""
        if not 0 <= initial_timestamp < 1 << 48:
            raise ValueError(f"initial_timestamp {initial_timestamp} does not fit the 48-bit signing timestamp")
        old = self.active
        start = max(initial_timestamp, old.timestamp if old is not None else 0)
        self.active = None if key is None else Signing(key, clock=self._clock, initial_timestamp=start,
                                                       stats=self.stats)  # fmt: skip
        self.source = source if key is not None else "none"
        for d in self._decoders:
            d.signing = self.active

    def setup_signing(self, msg: Any, armed: bool) -> str:
        """Apply a SETUP_SIGNING addressed to this vehicle; the STATUSTEXT that says what happened."""
        key = bytes(msg.secret_key)
        blank = not any(key) and msg.initial_timestamp == 0
        if armed:
            return "SETUP_SIGNING rejected: vehicle armed"
        if blank:
            if self.active is None:
                return "Signing already disabled"
            self.set_key(None, "none")
            self.key_changes += 1
            return "Signing disabled by SETUP_SIGNING"
        if len(key) != 32 or not any(key):
            return "SETUP_SIGNING rejected: key must be 32 bytes, not all zero"
        self.set_key(key, "SETUP_SIGNING", int(msg.initial_timestamp))
        self.key_changes += 1
        return "Signing key set by SETUP_SIGNING"

    def report_due(self) -> str | None:
        """A STATUSTEXT about refused frames, the first time and then at most every REPORT_PERIOD_S."""
        st = self.stats
        if st.rejected <= self._reported:
            return None
        now = self._now()
        if now - self._report_at < REPORT_PERIOD_S:
            return None
        self._reported = st.rejected
        self._report_at = now
        return f"Signing: refused {st.rejected_unsigned} unsigned {st.rejected_bad_signature} badsig " \
               f"{st.rejected_replay} replay"  # fmt: skip

    def describe(self) -> dict[str, Any]:
        return {"enabled": self.active is not None, "key_source": self.source, "key_changes": self.key_changes,
                "rejected": self.stats.rejected, **self.stats.as_dict()}  # fmt: skip
