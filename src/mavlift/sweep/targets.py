"""What a sweep's runs fly on (the targets a sweep file names, in their families) and the link faults it sets
both ways: the names ``spec`` checks and ``toml`` writes."""

from __future__ import annotations

TARGETS: tuple[str, ...] = ("offline", "emulator", "emulator-3d", "px4-sih", "px4-3d")
EMULATOR_TARGETS: frozenset[str] = frozenset({"emulator", "emulator-3d"})
PX4_TARGETS: frozenset[str] = frozenset({"px4-sih", "px4-3d"})
PLANT3D_TARGETS: frozenset[str] = frozenset({"emulator-3d", "px4-3d"})
#: Link faults given once for both directions (the emulator's ``X_down`` and ``X_up``).
BOTH_WAY_FAULTS: frozenset[str] = frozenset({"loss", "latency_s", "jitter_s", "duplicate", "reorder"})
