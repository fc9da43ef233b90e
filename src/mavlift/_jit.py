"""One place that decides whether the numerical kernels are compiled, and where their cache lives.

The kernels (plant right-hand side, laws, Remark 1, integrator) are written once as plain scalar Python
that numba can compile. ``MAVLIFT_NO_JIT=1`` runs the very same source uncompiled, which is how the
tests check that compilation changes nothing but speed.

Numba's ``cache=True`` checks only the source file of the function it compiled, not the files of the
kernels it calls: change ``model/dynamics.py`` and ``sim/integrate.py``'s cached closed loop would keep the
old physics. So the cache directory is keyed on a hash of every source file of mavlift and sim_plant: any
edit starts a fresh cache. ``NUMBA_CACHE_DIR``, if set, is the parent of those keyed directories; the
``KEEP_CACHES`` most recently used are kept, older ones deleted.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

JIT_ENABLED = os.environ.get("MAVLIFT_NO_JIT", "") not in ("1", "true", "yes")


def source_stamp() -> str:
    """A short hash of the kernels' source: mavlift's and sim_plant's .py files, names and contents."""
    roots = [Path(__file__).resolve().parent]
    spec = importlib.util.find_spec("sim_plant")
    if spec is not None and spec.submodule_search_locations:
        roots += [Path(p) for p in spec.submodule_search_locations]
    h = hashlib.sha256()
    for root in roots:
        for f in sorted(root.rglob("*.py")):
            h.update(f.relative_to(root.parent).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


#: Keyed cache directories kept (the newest by last use): each edit or upgrade of mavlift starts a new one.
KEEP_CACHES = 8


def cache_dir() -> Path:
    base = os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache")
    path = Path(base) / "mavlift-numba" / source_stamp()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError:
        path = Path(tempfile.gettempdir()) / "mavlift-numba" / source_stamp()
        path.mkdir(parents=True, exist_ok=True)
    prune_caches(path)
    return path


def prune_caches(current: Path, keep: int = KEEP_CACHES) -> None:
    """Mark ``current`` as used now and delete all but the ``keep`` most recently used sibling directories.

    Without it every edit or upgrade would leave its compiled kernels behind for good. A directory another
    process still uses was used recently, so it is among the kept ones (and numba recompiles what it misses).
    """
    with contextlib.suppress(OSError):
        os.utime(current)
    try:
        siblings = [p for p in current.parent.iterdir() if p.is_dir() and p != current]
        siblings.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return
    for old in siblings[max(keep - 1, 0) :]:
        shutil.rmtree(old, ignore_errors=True)


if JIT_ENABLED:
    import numba

    # Read by numba when each cached dispatcher is created, i.e. at the decorators below: set it first.
    numba.config.CACHE_DIR = str(cache_dir())  # type: ignore[attr-defined]

    def njit(fn: F) -> F:
        return numba.njit(cache=True, fastmath=False)(fn)  # type: ignore[return-value]

    def njit_parallel(fn: F) -> F:
        return numba.njit(cache=True, parallel=True)(fn)  # type: ignore[return-value]

    prange = numba.prange
else:

    def njit(fn: F) -> F:
        return fn

    def njit_parallel(fn: F) -> F:
        return fn

    prange = range  # type: ignore[misc]


#: The kernels each command compiles first (``module.function`` as numba names its cache index files): the
#: offline closed loop, the batched one of a Monte Carlo study, the law and Remark 1 (with a scipy integrator), a
#: mission's control step (and the swing observer's pair dynamics).
SIMULATE_KERNELS: tuple[str, ...] = ("integrate.run_kernel",)
MONTECARLO_KERNELS: tuple[str, ...] = ("integrate.run_batch_kernel",)
LAW_KERNELS: tuple[str, ...] = ("kernels.law_kernel", "kernels.remark1_kernel")
MISSION_KERNELS: tuple[str, ...] = (
    "step.step_kernel",
    "kernels.law_kernel_rows",
    "pair_model._k_predict",
    "pair_model._k_observe",
)

COMPILING_NOTE = "mavlift: compiling the numerical kernels (first run only) ..."


def cache_is_cold(kernels: Sequence[str], directory: Path | None = None) -> bool:
    """Whether one of ``kernels`` has no compiled copy in the cache ``directory`` (default: the one in use), i.e.
    its first call compiles it (tens of seconds on a small machine). False without the JIT."""
    if not JIT_ENABLED and directory is None:
        return False
    d = Path(numba.config.CACHE_DIR) if directory is None else directory  # type: ignore[attr-defined]
    return not all(any(d.rglob(f"{k}-*.nbi")) for k in kernels)


def announce_compile(kernels: Sequence[str], out: TextIO | None = None, directory: Path | None = None) -> bool:
    """One line on ``out`` (stderr) before a command whose kernels will compile first: without it the first run
    sat silent for its compilation. Whether it was said."""
    if not cache_is_cold(kernels, directory):
        return False
    stream = sys.stderr if out is None else out
    stream.write(COMPILING_NOTE + "\n")
    stream.flush()
    return True
