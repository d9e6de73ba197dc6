"""Compiled spatial hash over map points: O(N) build, nearest neighbour and k nearest over nearby cells,
and a voxel subsample on the same hash.

Cells are cubes of `cell_m`; an open-addressing table (numpy arrays) maps a cell's packed integer
coordinates to the run of its points in a cell-sorted order. Nothing is rebalanced: a rebuild costs
one pass over the points, far less than a KD-tree.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_OFFSET = 1 << 20  # cell coordinates in [-2^20, 2^20): +-100 km at 0.1 m cells
_EMPTY = np.int64(-1)


@njit(cache=True, inline="always")
def _pack(ix, iy, iz):
    return ((ix + _OFFSET) << 42) | ((iy + _OFFSET) << 21) | (iz + _OFFSET)


@njit(cache=True, inline="always")
def _slot(keys, key):
    mask = len(keys) - 1
    h = key ^ (key >> 29)  # mix the high (x, y) bits into the low ones the mask keeps
    h = h * np.int64(-4658895280553007687)
    i = (h ^ (h >> 32)) & mask
    while keys[i] != _EMPTY and keys[i] != key:
        i = (i + 1) & mask
    return i


@njit(cache=True, nogil=True)
def _build(points, cell_m):
    n = len(points)
    size = 1
    while size < 2 * n + 16:
        size *= 2
    keys = np.full(size, _EMPTY, dtype=np.int64)
    count = np.zeros(size, dtype=np.int64)
    slot_of = np.empty(n, dtype=np.int64)
    for j in range(n):
        key = _pack(np.int64(np.floor(points[j, 0] / cell_m)), np.int64(np.floor(points[j, 1] / cell_m)),
                    np.int64(np.floor(points[j, 2] / cell_m)))
        i = _slot(keys, key)
        keys[i] = key
        count[i] += 1
        slot_of[j] = i
    start = np.zeros(size, dtype=np.int64)
    total = 0
    for i in range(size):
        start[i] = total
        total += count[i]
    fill = start.copy()
    order = np.empty(n, dtype=np.int64)
    for j in range(n):
        i = slot_of[j]
        order[fill[i]] = j
        fill[i] += 1
    return keys, start, count, order


@njit(cache=True, nogil=True)
def _first_per_voxel(points, voxel_m):
    n = len(points)
    size = 1
    while size < 2 * n + 16:
        size *= 2
    keys = np.full(size, _EMPTY, dtype=np.int64)
    keep = np.empty(n, dtype=np.int64)
    kept = 0
    for j in range(n):
        key = _pack(np.int64(np.floor(points[j, 0] / voxel_m)), np.int64(np.floor(points[j, 1] / voxel_m)),
                    np.int64(np.floor(points[j, 2] / voxel_m)))
        i = _slot(keys, key)
        if keys[i] == _EMPTY:
            keys[i] = key
            keep[kept] = j
            kept += 1
    return keep[:kept]


def voxel_subsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """(N, 3) -> ascending indices of the first point in each occupied voxel of `voxel_m` (KISS-ICP's rule)."""
    return _first_per_voxel(np.ascontiguousarray(points, dtype=np.float64), float(voxel_m))


@njit(cache=True, inline="always")
def _gap(d, f):
    """Distance, in cells, from a point at fraction f in [0, 1) of its cell to the cell d steps away."""
    if d < 0:
        return f - d - 1.0
    return max(0.0, d - f)


@njit(cache=True, nogil=True)
def _nearest(points, keys, start, count, order, cell_m, queries, max_dist_m, hint):
    m = len(queries)
    dist = np.full(m, np.inf)
    idx = np.full(m, len(points), dtype=np.int64)
    rings = max(1, int(np.ceil(max_dist_m / cell_m)))
    for q in range(m):
        x, y, z = queries[q, 0], queries[q, 1], queries[q, 2]
        cx, cy, cz = int(np.floor(x / cell_m)), int(np.floor(y / cell_m)), int(np.floor(z / cell_m))
        fx, fy, fz = x / cell_m - cx, y / cell_m - cy, z / cell_m - cz
        best, best_j = max_dist_m * max_dist_m, -1
        h = hint[q]
        if 0 <= h < len(points):  # a previous match bounds the search from the start
            ex, ey, ez = points[h, 0] - x, points[h, 1] - y, points[h, 2] - z
            d2 = ex * ex + ey * ey + ez * ez
            if d2 < best:
                best, best_j = d2, h
        for ring in range(2):  # the own cell first: a close match prunes the others
            for dx in range(-rings * ring, rings * ring + 1):
                gx = _gap(dx, fx) * cell_m
                if gx * gx >= best:
                    continue
                for dy in range(-rings * ring, rings * ring + 1):
                    gy = _gap(dy, fy) * cell_m
                    if gx * gx + gy * gy >= best:
                        continue
                    for dz in range(-rings * ring, rings * ring + 1):
                        gz = _gap(dz, fz) * cell_m
                        if gx * gx + gy * gy + gz * gz >= best or (ring == 1 and dx == 0 and dy == 0 and dz == 0):
                            continue
                        i = _slot(keys, _pack(np.int64(cx + dx), np.int64(cy + dy), np.int64(cz + dz)))
                        if keys[i] == _EMPTY:
                            continue
                        for s in range(start[i], start[i] + count[i]):
                            j = order[s]
                            ex, ey, ez = points[j, 0] - x, points[j, 1] - y, points[j, 2] - z
                            d2 = ex * ex + ey * ey + ez * ez
                            if d2 < best:
                                best, best_j = d2, j
        if best_j >= 0:
            dist[q] = np.sqrt(best)
            idx[q] = best_j
    return dist, idx


@njit(cache=True, nogil=True)
def _k_nearest(points, keys, start, count, order, cell_m, which, k, rings):
    """(K, k) indices of the k nearest points within `rings` cells around points[which]; short lists
    repeat their nearest point (an isolated point gets a degenerate, not a wrong, neighbourhood)."""
    out = np.empty((len(which), k), dtype=np.int64)
    best_d = np.empty(k)
    best_j = np.empty(k, dtype=np.int64)
    for q in range(len(which)):
        x, y, z = points[which[q], 0], points[which[q], 1], points[which[q], 2]
        cx, cy, cz = int(np.floor(x / cell_m)), int(np.floor(y / cell_m)), int(np.floor(z / cell_m))
        fx, fy, fz = x / cell_m - cx, y / cell_m - cy, z / cell_m - cz
        found = 0
        for ring in range(2):
            for dx in range(-rings * ring, rings * ring + 1):
                gx = _gap(dx, fx) * cell_m
                if found == k and gx * gx >= best_d[k - 1]:
                    continue
                for dy in range(-rings * ring, rings * ring + 1):
                    gy = _gap(dy, fy) * cell_m
                    if found == k and gx * gx + gy * gy >= best_d[k - 1]:
                        continue
                    for dz in range(-rings * ring, rings * ring + 1):
                        gz = _gap(dz, fz) * cell_m
                        if (found == k and gx * gx + gy * gy + gz * gz >= best_d[k - 1]) or (
                                ring == 1 and dx == 0 and dy == 0 and dz == 0):
                            continue
                        i = _slot(keys, _pack(np.int64(cx + dx), np.int64(cy + dy), np.int64(cz + dz)))
                        if keys[i] == _EMPTY:
                            continue
                        for s in range(start[i], start[i] + count[i]):
                            j = order[s]
                            ex, ey, ez = points[j, 0] - x, points[j, 1] - y, points[j, 2] - z
                            d2 = ex * ex + ey * ey + ez * ez
                            if found < k:
                                pos = found
                                found += 1
                            elif d2 < best_d[k - 1]:
                                pos = k - 1
                            else:
                                continue
                            while pos > 0 and best_d[pos - 1] > d2:  # insertion into the sorted short list
                                best_d[pos] = best_d[pos - 1]
                                best_j[pos] = best_j[pos - 1]
                                pos -= 1
                            best_d[pos] = d2
                            best_j[pos] = j
        for c in range(k):
            out[q, c] = best_j[c] if c < found else best_j[0]
    return out


@njit(cache=True, nogil=True)
def _normals(points, keys, start, count, order, cell_m, which, k, rings):
    """(K, 3) smallest principal axes of the k nearest neighbours of points[which]."""
    nn = _k_nearest(points, keys, start, count, order, cell_m, which, k, rings)
    out = np.empty((len(which), 3))
    cov = np.empty((3, 3))
    for q in range(len(which)):
        mean = np.zeros(3)
        for c in range(k):
            for a in range(3):
                mean[a] += points[nn[q, c], a]
        mean /= k
        cov[:] = 0.0
        for c in range(k):
            j = nn[q, c]
            for a in range(3):
                for b in range(3):
                    cov[a, b] += (points[j, a] - mean[a]) * (points[j, b] - mean[b])
        out[q] = _smallest_axis(cov)
    return out


@njit(cache=True, inline="always")
def _smallest_axis(A):
    """Unit eigenvector of the smallest eigenvalue of a symmetric (3, 3) matrix, in closed form
    (trigonometric eigenvalue, then a cross product of two rows of A - lambda I): a LAPACK call per
    point costs more than the neighbour search."""
    p1 = A[0, 1] ** 2 + A[0, 2] ** 2 + A[1, 2] ** 2
    q = (A[0, 0] + A[1, 1] + A[2, 2]) / 3.0
    p2 = (A[0, 0] - q) ** 2 + (A[1, 1] - q) ** 2 + (A[2, 2] - q) ** 2 + 2.0 * p1
    axis = np.zeros(3)
    if p2 <= 1e-30:  # isotropic or empty: no preferred axis
        axis[2] = 1.0
        return axis
    p = np.sqrt(p2 / 6.0)
    b00, b11, b22 = (A[0, 0] - q) / p, (A[1, 1] - q) / p, (A[2, 2] - q) / p
    b01, b02, b12 = A[0, 1] / p, A[0, 2] / p, A[1, 2] / p
    r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
    phi = np.arccos(min(1.0, max(-1.0, r))) / 3.0
    lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    M = A.copy()
    for a in range(3):
        M[a, a] -= lam
    best = -1.0
    for a, b in ((0, 1), (0, 2), (1, 2)):
        c0 = M[a, 1] * M[b, 2] - M[a, 2] * M[b, 1]
        c1 = M[a, 2] * M[b, 0] - M[a, 0] * M[b, 2]
        c2 = M[a, 0] * M[b, 1] - M[a, 1] * M[b, 0]
        n2 = c0 * c0 + c1 * c1 + c2 * c2
        if n2 > best:
            best = n2
            axis[0], axis[1], axis[2] = c0, c1, c2
    if best > 1e-24 * p2 * p2:
        return axis / np.sqrt(best)
    # Two smallest eigenvalues equal (points on a line): any axis across the line will do.
    row = M[0]
    for a in range(1, 3):
        if M[a, 0] ** 2 + M[a, 1] ** 2 + M[a, 2] ** 2 > row[0] ** 2 + row[1] ** 2 + row[2] ** 2:
            row = M[a]
    if abs(row[0]) < 0.9 * np.sqrt(row[0] ** 2 + row[1] ** 2 + row[2] ** 2):
        axis[0], axis[1], axis[2] = 0.0, row[2], -row[1]
    else:
        axis[0], axis[1], axis[2] = -row[2], 0.0, row[0]
    return axis / np.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2 + 1e-300)


class PointGrid:
    """Spatial hash of points (N, 3) with cubic cells of `cell_m`."""

    def __init__(self, points: np.ndarray, cell_m: float):
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        self.cell_m = float(cell_m)
        self._table = _build(self.points, self.cell_m)

    def nearest(self, queries: np.ndarray, max_dist_m: float, hint: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(M, 3) -> distances (M,) (inf beyond max_dist_m) and indices (M,) (N where none), as cKDTree.query.

        hint : (M,) indices of likely matches (e.g. the previous iteration's; N for none): the result
        is the same, found sooner."""
        queries = np.ascontiguousarray(queries, dtype=np.float64)
        hint = np.full(len(queries), len(self.points), np.int64) if hint is None else np.ascontiguousarray(hint, np.int64)
        return _nearest(self.points, *self._table, self.cell_m, queries, float(max_dist_m), hint)

    def k_nearest(self, which: np.ndarray, k: int, reach_m: float) -> np.ndarray:
        """(K,) point indices -> (K, k) indices of their k nearest points (themselves included) among
        those at most about `reach_m` away (exact within reach_m)."""
        rings = max(1, int(np.ceil(reach_m / self.cell_m)))
        return _k_nearest(self.points, *self._table, self.cell_m, np.ascontiguousarray(which, dtype=np.int64),
                          int(k), rings)

    def normals(self, which: np.ndarray, k: int, reach_m: float) -> np.ndarray:
        """(K,) point indices -> (K, 3) unit normals: the smallest principal axis of their k_nearest."""
        rings = max(1, int(np.ceil(reach_m / self.cell_m)))
        return _normals(self.points, *self._table, self.cell_m, np.ascontiguousarray(which, dtype=np.int64),
                        int(k), rings)
