"""Numba kernels whose compiled code is cached on disk, so a user's first call loads it instead of compiling.

Kernels take `njit` from here: numba's, always with cache=True. numba writes the cache beside the
module (its `__pycache__`) or, where that is read-only (a system site-packages), under the user's
cache directory (~/.cache/numba; NUMBA_CACHE_DIR, when set, wins over both). A cache entry is keyed
by the argument types and the source file's time stamp, so an edited module recompiles once.
`warm_up` runs small calls at install time (`make setup`) so that the cache exists before the first
real call, and says per kernel whether it was loaded or compiled.

numba's start-up asks once whether BLAS is there (`numba.np.arraymath._HAVE_BLAS`) by importing
`scipy.linalg.cython_blas`, which imports all of scipy.linalg (0.18 s CPU with the numpy.testing and
numpy.f2py that scipy's array API layer brings): the same answer comes from finding that extension
module on disk. Every other check, where a kernel compiles np.dot or np.linalg, is numba's own, and
numba's compiled BLAS calls import the module themselves when they first run.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys
from typing import Callable

import numba
import numba.np.linalg


def _cython_blas_on_disk() -> bool:
    """Whether scipy.linalg.cython_blas is installed, found without importing scipy.linalg."""
    scipy = importlib.util.find_spec("scipy")
    if scipy is None or not scipy.submodule_search_locations:
        return False
    loader = (importlib.machinery.ExtensionFileLoader, importlib.machinery.EXTENSION_SUFFIXES)
    finder = importlib.machinery.FileFinder(os.path.join(scipy.submodule_search_locations[0], "linalg"), loader)
    return finder.find_spec("scipy.linalg.cython_blas") is not None


def _blas_probe_from_disk() -> None:
    """numba's start-up probe answered from disk; numba's own check everywhere else."""
    check = numba.np.linalg.ensure_blas

    def ensure_blas():
        probing = sys.modules.get("numba.np.arraymath")  # its module body runs the probe
        if probing is not None and not hasattr(probing, "_HAVE_BLAS") and _cython_blas_on_disk():
            return
        check()

    if "numba.np.arraymath" not in sys.modules:
        numba.np.linalg.ensure_blas = ensure_blas


_blas_probe_from_disk()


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
