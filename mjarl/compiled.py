"""numba's settings for every compiled kernel of mjarl (`mjarl.nn.kernels`, `mjarl.sim.kernels`, the zoo's
idm): IEEE semantics, so that a kernel gives the same bytes on every x86-64 CPU (no fastmath: no
reassociation and no contraction into fused multiply-adds; numpy's error model: a division by zero gives
inf or nan, as numpy does).

Caching: `cache=True` writes each compiled kernel beside its module (`__pycache__`) where that is writable,
else under the user's cache directory (numba's `NUMBA_CACHE_DIR`, default ~/.cache/numba), so a read-only
install still starts fast after its first run; where neither is writable the kernels compile each run.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numba

FASTMATH = False
"""Never true in mjarl: the machine-independence test fails if any kernel reassociates or contracts."""


def jit(fn: Callable[..., Any]) -> Any:
    """A kernel: `numba.njit` with mjarl's settings, cached on disk where a cache directory can be written."""
    try:
        return numba.njit(cache=True, fastmath=FASTMATH, error_model="numpy", nogil=True)(fn)
    except RuntimeError:  # no writable cache location: compile in memory each run
        return numba.njit(cache=False, fastmath=FASTMATH, error_model="numpy", nogil=True)(fn)


def inline(fn: Callable[..., Any]) -> Any:
    """A helper compiled into the kernels that call it."""
    return numba.njit(inline="always", fastmath=FASTMATH, error_model="numpy")(fn)
