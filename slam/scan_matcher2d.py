"""Correlative 2D scan matching (Olson 2009) on a multi-resolution likelihood field.

The field of a set of world points is exp(-d^2 / 2 sigma^2), d the distance to the nearest point,
on a grid (row = y, col = x). A pose's score is the mean field value at the scan's endpoints.
The exhaustive search over a window of (x, y, theta) is pruned by branch and bound over a stack
of max-pooled fields: level l holds, in cell q, the maximum of the fine field over the 2^l x 2^l
cells from q, so a level-l candidate's score bounds every fine candidate under it (Cartographer's
fast correlative matcher).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy import ndimage


@dataclass(frozen=True)
class LikelihoodField:
    """levels[l] : (H, W) float32 field max-pooled over 2^l cells; origin_xy : world (x, y) of
    cell (0, 0)'s centre; resolution_m : cell size."""

    levels: tuple
    origin_xy: np.ndarray
    resolution_m: float

    @property
    def field(self) -> np.ndarray:
        return self.levels[0]


def likelihood_field(points_xy: np.ndarray, resolution_m: float, sigma_m: float, margin_m: float,
                     n_levels: int) -> LikelihoodField:
    """The field of world points (K, 2) over their bounding box grown by `margin_m`."""
    lo = points_xy.min(axis=0) - margin_m
    hi = points_xy.max(axis=0) + margin_m
    shape = (int(np.ceil((hi[1] - lo[1]) / resolution_m)) + 1, int(np.ceil((hi[0] - lo[0]) / resolution_m)) + 1)
    rc = np.round((points_xy[:, ::-1] - lo[::-1]) / resolution_m).astype(np.int64)
    free = np.ones(shape, bool)
    free[rc[:, 0], rc[:, 1]] = False
    d_m = ndimage.distance_transform_edt(free) * resolution_m
    field = np.exp(-0.5 * (d_m / sigma_m) ** 2).astype(np.float32)
    levels = [field]
    for level in range(1, n_levels):
        step = 1 << (level - 1)
        prev = levels[-1]
        pooled = prev.copy()
        pooled[:-step, :] = np.maximum(prev[:-step, :], prev[step:, :])
        out = pooled.copy()
        out[:, :-step] = np.maximum(pooled[:, :-step], pooled[:, step:])
        levels.append(out)
    return LikelihoodField(tuple(levels), lo.astype(np.float64), float(resolution_m))


@njit(cache=True)
def _score(grid, rows, cols, dr, dc):
    h, w = grid.shape
    total = 0.0
    for m in range(rows.shape[0]):
        r, c = rows[m] + dr, cols[m] + dc
        if 0 <= r < h and 0 <= c < w:
            total += grid[r, c]
    return total


@njit(cache=True)
def _branch_and_bound(levels, rows, cols, half_cells, min_total):
    """Best (angle index, row offset, col offset, total score) over offsets in
    [-half_cells, half_cells]^2 for each angle's (A, M) cell indices; -1 when none beats min_total."""
    top = len(levels) - 1
    size = 1 << top
    n_side = (2 * half_cells + size) // size
    n_angles = rows.shape[0]
    cap = n_angles * n_side * n_side + 4 * top * 64 + 64
    stack_a = np.empty(cap, np.int64)
    stack_r = np.empty(cap, np.int64)
    stack_c = np.empty(cap, np.int64)
    stack_l = np.empty(cap, np.int64)
    stack_s = np.empty(cap, np.float64)
    # Top level candidates, pushed lowest score first so that the best pops first.
    n0 = n_angles * n_side * n_side
    scores0 = np.empty(n0)
    k = 0
    for a in range(n_angles):
        for i in range(n_side):
            for j in range(n_side):
                scores0[k] = _score(levels[top], rows[a], cols[a], -half_cells + i * size, -half_cells + j * size)
                k += 1
    order = np.argsort(scores0)
    n = 0
    for t in range(n0):
        k = order[t]
        a = k // (n_side * n_side)
        i = (k // n_side) % n_side
        j = k % n_side
        stack_a[n], stack_r[n], stack_c[n] = a, -half_cells + i * size, -half_cells + j * size
        stack_l[n], stack_s[n] = top, scores0[k]
        n += 1
    best_a, best_r, best_c, best_s = -1, 0, 0, min_total
    child_s = np.empty(4)
    child_r = np.empty(4, np.int64)
    child_c = np.empty(4, np.int64)
    while n > 0:
        n -= 1
        a, r0, c0, level, s = stack_a[n], stack_r[n], stack_c[n], stack_l[n], stack_s[n]
        if s <= best_s:
            continue
        if level == 0:
            best_a, best_r, best_c, best_s = a, r0, c0, s
            continue
        half = 1 << (level - 1)
        m = 0
        for di in range(2):
            for dj in range(2):
                r, c = r0 + di * half, c0 + dj * half
                if r > half_cells or c > half_cells:
                    continue
                child_r[m], child_c[m] = r, c
                child_s[m] = _score(levels[level - 1], rows[a], cols[a], r, c)
                m += 1
        idx = np.argsort(child_s[:m])
        for t in range(m):
            q = idx[t]
            if child_s[q] > best_s:
                stack_a[n], stack_r[n], stack_c[n] = a, child_r[q], child_c[q]
                stack_l[n], stack_s[n] = level - 1, child_s[q]
                n += 1
    return best_a, best_r, best_c, best_s


def correlative_match(field: LikelihoodField, points_xy: np.ndarray, guess_xyt: np.ndarray, window_m: float,
                      window_rad: float, step_rad: float, min_score: float = 0.0) -> tuple[np.ndarray, float]:
    """Best pose (x, y, theta) of the scan points (M, 2, sensor frame) within +-window_m and
    +-window_rad of `guess_xyt` (3,), and its score (mean field value in [0, 1]); score -1 when
    no pose reaches `min_score`."""
    n_steps = max(int(np.ceil(window_rad / step_rad)), 0)
    thetas = guess_xyt[2] + step_rad * np.arange(-n_steps, n_steps + 1)
    c, s = np.cos(thetas)[:, None], np.sin(thetas)[:, None]
    x = c * points_xy[:, 0] - s * points_xy[:, 1] + guess_xyt[0]   # (A, M)
    y = s * points_xy[:, 0] + c * points_xy[:, 1] + guess_xyt[1]
    res = field.resolution_m
    cols = np.round((x - field.origin_xy[0]) / res).astype(np.int64)
    rows = np.round((y - field.origin_xy[1]) / res).astype(np.int64)
    half = max(int(np.ceil(window_m / res)), 0)
    m = len(points_xy)
    a, dr, dc, total = _branch_and_bound(field.levels, rows, cols, half, min_score * m)
    if a < 0:
        return guess_xyt.copy(), -1.0
    # The offsets move the rounded cells; the pose moves by the same whole cells.
    pose = np.array([guess_xyt[0] + dc * res, guess_xyt[1] + dr * res, thetas[a]])
    return pose, float(total / m)
