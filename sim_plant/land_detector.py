"""The autopilot's land detector: whether a vehicle is landed, and when it took off or landed.

Two kinds (``[fidelity] land_detector``): ``"contact"``, landed exactly while the vehicle stands on its support;
``"px4"``, PX4's (measured on PX4 SITL, docs/conformance.md): landed on the support at low thrust only after a
delay, and not landed on the support at OFFBOARD thrust (PX4 SITL said "Takeoff detected" at thrust 0.2).
No socket, no physics: ``Autopilot`` hands in the support contact, the thrust verdict and the mode.
"""

from __future__ import annotations

from typing import Literal

#: PX4's land detector: "Landing detected" this long after the touchdown in Land [s] (after its slow last metre),
#: and after any other touchdown (a failsafe's descent, low thrust on the ground) [s].
LAND_DETECT_IN_LAND_S = 3.3
LAND_DETECT_S = 1.0


class LandDetector:
    """One vehicle's land detector; ``landed`` its verdict, ``airborne`` between "Takeoff detected" and "Landing
    detected" (times in emulator seconds)."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.landed = True
        self.airborne = False
        self._contact_since: float | None = None  # on the support at low thrust since [s]

    def is_landed(self, on_support: bool) -> bool:
        """The verdict: on the support ("contact"), or PX4's (after its delay, at low thrust)."""
        return on_support if self.kind == "contact" else self.landed

    def update(self, now: float, *, on_support: bool, armed: bool, thrust_low: bool,
               in_land: bool) -> Literal["takeoff", "landing"] | None:  # fmt: skip
        """Advance to ``now``; "takeoff" or "landing" when the detector says so (the autopilot's text), else None.
        ``thrust_low``: the thrust PX4's detector calls low; ``in_land``: flying AUTO.LAND (the longer delay)."""
        px4_like = self.kind == "px4"
        contact = on_support and (not px4_like or not armed or thrust_low)
        said: Literal["takeoff", "landing"] | None = None
        if armed and not contact and not self.airborne:
            self.airborne = True
            said = "takeoff"
        if not contact:
            self.landed = False
            self._contact_since = None
            return said
        if self.landed:
            return said
        if self._contact_since is None:
            self._contact_since = now
        delay = 0.0
        if px4_like and armed:
            delay = LAND_DETECT_IN_LAND_S if in_land else LAND_DETECT_S
        if now - self._contact_since >= delay:
            self.landed = True
            if armed and self.airborne:
                said = "landing"
            self.airborne = False
        return said
