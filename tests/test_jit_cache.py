"""The compiled-kernel cache: one directory per source version, old ones pruned by last use."""

from __future__ import annotations

import os
from pathlib import Path

from mavlift._jit import KEEP_CACHES, prune_caches


def test_old_cache_directories_are_pruned_by_last_use(tmp_path: Path) -> None:
    root = tmp_path / "mavlift-numba"
    old = []
    for k in range(KEEP_CACHES + 4):  # stamp directories last used k hours ago, newest first
        d = root / f"stamp{k:02d}"
        d.mkdir(parents=True)
        (d / "kernel.nbi").write_text("x")
        t = 1_700_000_000 - 3600 * k
        os.utime(d, (t, t))
        old.append(d)
    current = root / "current"
    current.mkdir()
    os.utime(current, (1_600_000_000, 1_600_000_000))  # even if it looked old: it is being used now
    prune_caches(current)
    kept = sorted(p.name for p in root.iterdir())
    assert "current" in kept and len(kept) == KEEP_CACHES
    # The most recently used stamp directories survive, the oldest are gone.
    assert [p.name for p in old[: KEEP_CACHES - 1]] == sorted(n for n in kept if n != "current")
    assert not any(p.exists() for p in old[KEEP_CACHES - 1 :])
