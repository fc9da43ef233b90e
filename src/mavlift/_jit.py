"""One place that decides whether the numerical kernels are compiled.

The kernels (plant right-hand side, laws, Remark 1, integrator) are written once as plain scalar Python
that numba can compile. ``MAVLIFT_NO_JIT=1`` runs the very same source uncompiled, which is how the
tests check that compilation changes nothing but speed.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

JIT_ENABLED = os.environ.get("MAVLIFT_NO_JIT", "") not in ("1", "true", "yes")

if JIT_ENABLED:
    import numba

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
