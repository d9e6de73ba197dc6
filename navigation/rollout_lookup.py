"""The local costmap's distance field as the DWA reads it along its rollouts, in one compiled pass:
for every pose of every rollout, the smallest field value under the footprint's outline points.

The field is padded wide enough for any rollout from the window's centre (0 in the padding and on
the window's border ring, so poses past the window count as blocked): no bounds tests.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from navigation.costmap import Costmap


class PaddedCostmap:
    """field : (H', W') float32 distance (m) to the nearest lethal or unknown cell centre, its border
    ring zeroed, padded by `pad` cells on every side."""

    def __init__(self, costmap: Costmap, reach_m: float):
        self.pad = int(np.ceil(reach_m / costmap.resolution_m)) + 2
        field = costmap.distance_m.astype(np.float32, copy=True)
        field[[0, -1], :] = 0.0
        field[:, [0, -1]] = 0.0
        self.field = np.pad(field, self.pad)
        self.width = self.field.shape[1]
        self.origin_xy = costmap.origin_xy
        self.resolution_m = costmap.resolution_m

    def lookup(self, traj: np.ndarray, outline_body: np.ndarray) -> np.ndarray:
        """traj (N, T, 3) x, y, yaw; outline_body (P, 2) metres in the body frame -> (N, T) float32,
        the field's minimum (m) under the outline at each pose."""
        traj = np.ascontiguousarray(traj, dtype=np.float64)
        body = np.ascontiguousarray(outline_body / self.resolution_m, dtype=np.float64)
        return _lookup(traj, body, self.field.ravel(), self.width, float(self.pad),
                       float(self.origin_xy[0]), float(self.origin_xy[1]), float(self.resolution_m))


@njit(cache=True, nogil=True)
def _lookup(traj, body_cells, field, width, pad, origin_x, origin_y, res):
    n, steps = traj.shape[0], traj.shape[1]
    clearance = np.empty((n, steps), np.float32)
    inv = 1.0 / res
    last = field.size - 1
    for i in range(n):
        for j in range(steps):
            cx = (traj[i, j, 0] - origin_x) * inv + pad
            cy = (traj[i, j, 1] - origin_y) * inv + pad
            c, s = math.cos(traj[i, j, 2]), math.sin(traj[i, j, 2])
            best = np.float32(np.inf)
            for k in range(body_cells.shape[0]):
                col = int(cx + c * body_cells[k, 0] - s * body_cells[k, 1])
                row = int(cy + s * body_cells[k, 0] + c * body_cells[k, 1])
                flat = min(max(row * width + col, 0), last)
                if field[flat] < best:
                    best = field[flat]
            clearance[i, j] = best
    return clearance
