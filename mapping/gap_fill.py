"""The ground's unseen cells filled from the seen ones: normalised convolution with a Gaussian,
and where that reaches no seen cell, the nearest seen cell.

This is scipy's gaussian_filter (sigma 1.5, truncate 3.0, mode "constant") and
distance_transform_edt(return_indices=True), compiled: called once per sweep on grids of a few
hundred cells, scipy's per-call overheads cost more than the work. The kernels follow scipy's
arithmetic and tie-breaking, so the heights are scipy's to the bit
(tests/test_projection_kernels.py compares them with scipy on random grids).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# The smoothing's weights, computed as scipy computes them (reversed for its correlation).
SMOOTH_SIGMA, SMOOTH_TRUNCATE = 1.5, 3.0


def _gaussian_weights(sigma: float, truncate: float) -> np.ndarray:
    radius = int(truncate * float(sigma) + 0.5)
    x = np.arange(-radius, radius + 1)
    phi_x = np.exp(-0.5 / (sigma * sigma) * x ** 2)
    return np.ascontiguousarray((phi_x / phi_x.sum())[::-1])


SMOOTH_WEIGHTS = _gaussian_weights(SMOOTH_SIGMA, SMOOTH_TRUNCATE)


@njit(cache=True, nogil=True)
def smooth(a, weights):
    """scipy's gaussian_filter of (h, w) with this (symmetric) kernel and zeros beyond the edges:
    its correlate1d along axis 0, then along axis 1, each output the centre term plus the pairs
    from the outermost in (its summation order)."""
    h, w = a.shape
    r = weights.shape[0] // 2
    rows = np.zeros((h + 2 * r, w))
    rows[r:r + h] = a
    mid = np.zeros((h, w + 2 * r))
    for i in range(h):
        for k in range(w):
            mid[i, r + k] = rows[i + r, k] * weights[r]
        for j in range(-r, 0):
            for k in range(w):
                mid[i, r + k] += (rows[i + r + j, k] + rows[i + r - j, k]) * weights[r + j]
    out = np.empty((h, w))
    for i in range(h):
        for k in range(w):
            out[i, k] = mid[i, r + k] * weights[r]
        for j in range(-r, 0):
            for k in range(w):
                out[i, k] += (mid[i, r + k + j] + mid[i, r + k - j]) * weights[r + j]
    return out


@njit(cache=True, nogil=True)
def _voronoi_line(f_along, f_across, across, g, take):
    """One line of scipy's exact Euclidean feature transform (Maurer et al. 2003, as in its
    ni_morphology.c, in integers where it uses integer-valued doubles). f_along, f_across (n,):
    the nearest feature found so far for each cell of the line, its coordinate along the line
    and across it (f_along -1: none); across: the line's own coordinate across. -> take (n,),
    the cell whose feature each cell takes; False (take unwritten) where the line has none."""
    n = f_along.shape[0]
    top = -1
    for i in range(n):
        if f_along[i] < 0:
            continue
        tw = f_across[i] - across
        w_sq = tw * tw
        while top >= 1:
            i1, i2 = g[top], g[top - 1]
            a = f_along[i1] - f_along[i2]
            b = f_along[i] - f_along[i1]
            c = a + b
            tu, tv = f_across[i2] - across, f_across[i1] - across
            if c * tv * tv - b * tu * tu - a * w_sq - a * b * c <= 0:
                break
            top -= 1
        top += 1
        g[top] = i
    if top < 0:
        return False
    k = 0
    for i in range(n):
        t0, t1 = f_along[g[k]] - i, f_across[g[k]] - across
        delta1 = t0 * t0 + t1 * t1
        while k < top:
            t0, t1 = f_along[g[k + 1]] - i, f_across[g[k + 1]] - across
            delta2 = t0 * t0 + t1 * t1
            if delta1 <= delta2:
                break
            delta1 = delta2
            k += 1
        take[i] = g[k]
    return True


@njit(cache=True, nogil=True)
def nearest_feature(feature):
    """(h, w) bool -> the (row, col) of each cell's nearest feature cell, (h, w) each: scipy's
    distance_transform_edt(~feature, return_indices=True), its ties broken as it breaks them."""
    h, w = feature.shape
    near_r, near_c = np.full((h, w), -1, np.int64), np.zeros((h, w), np.int64)
    g, take = np.empty(max(h, w), np.int64), np.empty(max(h, w), np.int64)
    f_along, f_across = np.empty(h, np.int64), np.full(h, 0, np.int64)
    for c in range(w):   # along the columns (one without a feature keeps -1), then along the rows
        for r in range(h):
            f_along[r] = r if feature[r, c] else -1
            f_across[r] = c if feature[r, c] else 0
        if _voronoi_line(f_along, f_across, c, g, take):
            for r in range(h):
                near_r[r, c], near_c[r, c] = f_along[take[r]], f_across[take[r]]
    f_along, f_across = np.empty(w, np.int64), np.empty(w, np.int64)
    for r in range(h):
        for c in range(w):
            f_along[c] = near_c[r, c] if near_r[r, c] >= 0 else -1
            f_across[c] = near_r[r, c]
        if _voronoi_line(f_along, f_across, r, g, take):
            for c in range(w):
                near_r[r, c], near_c[r, c] = f_across[take[c]], f_along[take[c]]
    return near_r, near_c


@njit(cache=True, nogil=True)
def _fill_gaps(z_low, accepted, weights):
    """Accepted cells as measured; the others by normalised convolution of the accepted cells,
    or, where it reaches none (weight <= 1e-3), the nearest accepted cell. -> heights (h, w)."""
    h, w = z_low.shape
    values, mass = np.zeros((h, w)), np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            if accepted[r, c]:
                values[r, c], mass[r, c] = z_low[r, c], 1.0
    num, den = smooth(values, weights), smooth(mass, weights)
    heights = np.empty((h, w))
    far = False
    for r in range(h):
        for c in range(w):
            if accepted[r, c]:
                heights[r, c] = z_low[r, c]
            elif den[r, c] > 1e-3:
                heights[r, c] = num[r, c] / den[r, c]
            else:
                far = True
    if far:
        near_r, near_c = nearest_feature(accepted)
        for r in range(h):
            for c in range(w):
                if not accepted[r, c] and not den[r, c] > 1e-3:
                    heights[r, c] = z_low[near_r[r, c], near_c[r, c]]
    return heights


def fill_gaps(z_low: np.ndarray, accepted: np.ndarray) -> np.ndarray:
    """(h, w) heights, (h, w) bool seen-and-accepted -> (h, w) heights with every cell filled."""
    return _fill_gaps(np.ascontiguousarray(z_low, dtype=np.float64), np.ascontiguousarray(accepted, dtype=np.bool_),
                      SMOOTH_WEIGHTS)
