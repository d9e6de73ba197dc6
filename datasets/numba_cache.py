"""Numba kernels whose compiled code is cached on disk, so a user's first call loads it instead of compiling.

Kernels take `njit` from here: numba's, always with cache=True. numba writes the cache beside the
module (its `__pycache__`) or, where that is read-only (a system site-packages), under the user's
cache directory (~/.cache/numba; NUMBA_CACHE_DIR, when set, wins over both). A cache entry is keyed
by the argument types and the source file's time stamp, so an edited module recompiles once.
`warm_up` runs small calls at install time (`make setup`) so that the cache exists before the first
real call, and says per kernel whether it was loaded or compiled.
"""

from __future__ import annotations

from typing import Callable

import numba


def njit(*args, **options):
    """`numba.njit` with cache=True; used bare (`@njit`) or with options (`@njit(nogil=True)`)."""
    options["cache"] = True
    return numba.njit(*args, **options)


def cache_counts(kernel) -> tuple[int, int]:
    """(signatures loaded from the cache, signatures compiled) of a numba dispatcher in this process."""
    return sum(kernel.stats.cache_hits.values()), sum(kernel.stats.cache_misses.values())


def warm_up(kernels: dict[str, object], call: Callable[[], object]) -> dict[str, str]:
    """Run `call` (the kernels' public caller on small inputs, so the argument types are the production
    ones) and return {name: "loaded" | "compiled" | "not run"}, what it did for each kernel of `kernels`."""
    before = {name: cache_counts(kernel) for name, kernel in kernels.items()}
    call()
    report = {}
    for name, kernel in kernels.items():
        hits, misses = (now - then for now, then in zip(cache_counts(kernel), before[name]))
        report[name] = "compiled" if misses else "loaded" if hits else "not run"
    return report
