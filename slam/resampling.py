"""Low-variance resampling, the KLD-adaptive sample count (Fox 2003, as Nav2 applies it) and the
tempering of a likelihood that would leave too few effective samples.

Nav2 draws one sample at a time and stops once the count exceeds the KLD bound for the number of
histogram cells hit so far. Here the same rule is evaluated for every prefix of one shuffled
low-variance draw: one compiled pass counts the cells hit so far (a small hash set of cell keys)
and stops at the first prefix that is large enough, as Nav2 does.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numba import njit

from slam.histogram_cells import lookup, table_bits, yaw_bin


def low_variance_indices(weights: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n,) indices drawn from normalised weights (M,) with one random offset (systematic sampling)."""
    cdf = np.cumsum(weights)
    cdf /= cdf[-1]
    points = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(cdf, points, side="right"), len(weights) - 1)


def kld_limit(k: np.ndarray, pf_err: float, pf_z: float, min_n: int, max_n: int) -> np.ndarray:
    """(K,) samples needed for k occupied cells (Nav2's pf_resample_limit, pf_z used as the quantile).

    One cell needs min_n: Nav2 returns max_n there, so a set that has collapsed into a single
    cell, the most certain state, would keep every particle.
    """
    k = np.asarray(k, dtype=np.float64)
    km1 = np.maximum(k - 1.0, 1.0)
    b = 2.0 / (9.0 * km1)
    x = 1.0 - b + np.sqrt(b) * pf_z
    n = np.ceil(km1 / (2.0 * pf_err) * x**3)
    return np.clip(np.where(k <= 1, min_n, n), min_n, max_n).astype(np.int64)


@lru_cache(maxsize=8)
def _kld_table(pf_err: float, pf_z: float, min_n: int, max_n: int) -> np.ndarray:
    """(max_n + 1,) kld_limit for 0..max_n occupied cells."""
    return kld_limit(np.arange(max_n + 1), pf_err, pf_z, min_n, max_n)


@njit(cache=True, nogil=True)
def _first_enough(particles, draw, limit, bin_m, bin_rad):
    """The first prefix length c of the drawn particles whose c exceeds limit[cells they hit],
    else len(draw). A cell is a particle's (x, y, yaw) histogram bin."""
    n = draw.shape[0]
    n_yaw = np.int64(np.ceil(2.0 * np.pi / bin_rad))
    bits = table_bits(n)
    table_key = np.empty(1 << bits, dtype=np.int64)
    table_cell = np.full(1 << bits, -1, dtype=np.int64)
    cells = 0
    for c in range(n):
        x, y, yaw = particles[draw[c], 0], particles[draw[c], 1], particles[draw[c], 2]
        # 2^21 cells per axis: 1 000 km at 0.5 m, ample for any map
        key = (((np.int64(np.floor(x / bin_m)) + (1 << 20)) << 42)
               | ((np.int64(np.floor(y / bin_m)) + (1 << 20)) << 21) | yaw_bin(yaw, bin_rad, n_yaw))
        slot = lookup(table_key, table_cell, key, bits)
        if table_cell[slot] < 0:
            table_key[slot], table_cell[slot] = key, cells
            cells += 1
        if c + 1 > limit[cells]:
            return c + 1
    return n


def kld_sample_count(particles: np.ndarray, weights: np.ndarray, rng: np.random.Generator, min_n: int,
                     max_n: int, pf_err: float, pf_z: float, bin_m: float, bin_rad: float) -> int:
    """How many samples the weighted set (M, 3), (M,) needs by the KLD bound, in [min_n, max_n]."""
    draw = low_variance_indices(weights, max_n, rng)[rng.permutation(max_n)]
    n = _first_enough(np.ascontiguousarray(particles, dtype=np.float64), draw,
                      _kld_table(float(pf_err), float(pf_z), int(min_n), int(max_n)), float(bin_m), float(bin_rad))
    return int(np.clip(n, min_n, max_n))


def effective_sample_size(log_w: np.ndarray) -> np.ndarray:
    """(..., ) 1 / sum(w^2) of the normalised weights exp(log_w) over the last axis."""
    w = np.exp(log_w - log_w.max(axis=-1, keepdims=True))
    w /= w.sum(axis=-1, keepdims=True)
    return 1.0 / np.sum(w * w, axis=-1)


def tempering_exponent(log_l: np.ndarray, log_prior: np.ndarray, min_ess_ratio: float,
                       steps: int = 24, smallest: float = 1e-3) -> float:
    """The largest exponent b in [smallest, 1] (on a geometric grid) for which the weights
    prior * likelihood^b (log_l, log_prior: (M,)) keep an effective sample size of at least
    min_ess_ratio * M (adaptive tempering, as in annealed importance sampling)."""
    grid = np.geomspace(1.0, smallest, steps)
    ess = effective_sample_size(grid[:, None] * log_l[None, :] + log_prior[None, :])
    ok = np.flatnonzero(ess >= min_ess_ratio * log_l.shape[0])
    return float(grid[ok[0]]) if ok.size else smallest
