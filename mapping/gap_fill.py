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
    from the outermost in (its summation order). Row views and the weight held in a local: the
    inner loops vectorise (each output keeps its order of operations)."""
    h, w = a.shape
    r = weights.shape[0] // 2
    rows = np.zeros((h + 2 * r, w))
    rows[r:r + h] = a
    mid = np.zeros((h, w + 2 * r))
    centre = weights[r]
    for i in range(h):
        dst, src = mid[i, r:r + w], rows[i + r]
        for k in range(w):
            dst[k] = src[k] * centre
        for j in range(-r, 0):
            wj = weights[r + j]
            up, down = rows[i + r + j], rows[i + r - j]
            for k in range(w):
                dst[k] += (up[k] + down[k]) * wj
    out = np.empty((h, w))
    for i in range(h):
        dst, src = out[i], mid[i]
        for k in range(w):
            dst[k] = src[r + k] * centre
        for j in range(-r, 0):
            wj = weights[r + j]
            left, right = src[r + j:r + j + w], src[r - j:r - j + w]
            for k in range(w):
                dst[k] += (left[k] + right[k]) * wj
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
    return nearest_feature_in_rows(feature, np.ones(feature.shape[0], np.bool_))


@njit(cache=True, nogil=True)
def nearest_feature_in_rows(feature, rows):
    """`nearest_feature`, valid in the rows where `rows` (h,) is True (the second pass, along
    the rows, skips the others)."""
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
        if not rows[r]:
            continue
        for c in range(w):
            f_along[c] = near_c[r, c] if near_r[r, c] >= 0 else -1
            f_across[c] = near_r[r, c]
        if _voronoi_line(f_along, f_across, r, g, take):
            for c in range(w):
                near_r[r, c], near_c[r, c] = f_across[take[c]], f_along[take[c]]
    return near_r, near_c


@njit(cache=True, nogil=True)
def _fill_gaps(z_low, accepted, weights, wanted):
    """Accepted cells as measured; the others by normalised convolution of the accepted cells,
    or, where it reaches none (weight <= 1e-3), the nearest accepted cell, searched for in the
    rows of such cells that are `wanted` (h, w) only (elsewhere NaN). -> heights (h, w)."""
    h, w = z_low.shape
    values, mass = np.zeros((h, w)), np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            if accepted[r, c]:
                values[r, c], mass[r, c] = z_low[r, c], 1.0
    num, den = smooth(values, weights), smooth(mass, weights)
    heights = np.empty((h, w))
    far_rows = np.zeros(h, np.bool_)   # rows with a wanted cell that the convolution does not reach
    for r in range(h):
        for c in range(w):
            if accepted[r, c]:
                heights[r, c] = z_low[r, c]
            elif den[r, c] > 1e-3:
                heights[r, c] = num[r, c] / den[r, c]
            else:
                heights[r, c] = np.nan
                far_rows[r] |= wanted[r, c]
    if far_rows.any():
        near_r, near_c = nearest_feature_in_rows(accepted, far_rows)
        for r in range(h):
            if not far_rows[r]:
                continue
            for c in range(w):
                if not accepted[r, c] and not den[r, c] > 1e-3:
                    heights[r, c] = z_low[near_r[r, c], near_c[r, c]]
    return heights


def fill_gaps(z_low: np.ndarray, accepted: np.ndarray, wanted: np.ndarray | None = None) -> np.ndarray:
    """(h, w) heights, (h, w) bool seen-and-accepted -> (h, w) heights with every cell filled,
    or with `wanted` (h, w) bool at least the wanted cells (the nearest-cell search, the costly
    part, runs only in rows that hold a wanted cell it fills; other cells may stay NaN)."""
    if wanted is None:
        wanted = np.ones(np.shape(z_low), np.bool_)
    return _fill_gaps(np.ascontiguousarray(z_low, dtype=np.float64), np.ascontiguousarray(accepted, dtype=np.bool_),
                      SMOOTH_WEIGHTS, np.ascontiguousarray(wanted, dtype=np.bool_))
