"""The local costmap's distance field as the DWA reads it along its rollouts, in compiled passes:
for every pose of every rollout, the smallest field value under the footprint's outline points.

The field is padded wide enough for any rollout from the window's centre (0 in the padding and on
the window's border ring, so poses past the window count as blocked): no bounds tests.

`arcs` makes the dynamic window's constant-velocity arcs and reads them in one pass: the samples
that share an omega share every step's yaw, so the outline's rotated offsets are formed once for
them. Each cell index is computed with the same operations, in the same order, as a separate
rollout and `lookup` would: the results are the same to the bit.
"""

from __future__ import annotations

import math

import numpy as np

from datasets.numba_cache import njit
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

    def _grid(self) -> tuple:
        return (self.field.ravel(), self.width, float(self.pad), float(self.origin_xy[0]),
                float(self.origin_xy[1]), float(self.resolution_m))

    def body_cells(self, outline_body: np.ndarray) -> np.ndarray:
        """(P, 2) metres in the body frame -> (2, P) contiguous x and y in cells."""
        return np.ascontiguousarray((outline_body / self.resolution_m).T, dtype=np.float64)

    def lookup(self, traj: np.ndarray, outline_body: np.ndarray) -> np.ndarray:
        """traj (N, T, 3) x, y, yaw; outline_body (P, 2) metres in the body frame -> (N, T) float32,
        the field's minimum (m) under the outline at each pose."""
        traj = np.ascontiguousarray(traj, dtype=np.float64)
        return _lookup(traj, self.body_cells(outline_body), *self._grid())

    def arcs(self, pose: np.ndarray, v_mps: np.ndarray, omega_radps: np.ndarray, steps_s: np.ndarray,
             body_cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rollouts of every (v, omega) pair, v (V,) outer, omega (W,) inner, from pose (x, y, yaw)
        at the times steps_s (T,), and the field's minimum under the outline (body_cells from
        `body_cells`) at each of their poses -> traj (V W, T, 3), field_min (V W, T) float32."""
        return _arcs(float(pose[0]), float(pose[1]), float(pose[2]), np.ascontiguousarray(v_mps, np.float64),
                     np.ascontiguousarray(omega_radps, np.float64), np.ascontiguousarray(steps_s, np.float64),
                     body_cells, *self._grid())

    def curves(self, pose: np.ndarray, kappa: np.ndarray, arc_m: np.ndarray, body_cells: np.ndarray) -> np.ndarray:
        """Curves of curvature kappa (K,) (1/m) from pose (x, y, yaw), poses at the arc lengths arc_m
        (S,) -> (K, S) float32, the field's minimum under the outline at each pose."""
        return _curves(float(pose[0]), float(pose[1]), float(pose[2]), kappa, arc_m, body_cells, *self._grid())


@njit(nogil=True, inline="always")
def _outline_min(field, width, last, cx, cy, c, s, bx, by):
    """The field's minimum under the outline (body cells bx, by) turned by (c, s) = (cos, sin) yaw
    and placed at the padded cell (cx, cy)."""
    best = np.float32(np.inf)
    for k in range(bx.size):
        col = int(cx + c * bx[k] - s * by[k])
        row = int(cy + s * bx[k] + c * by[k])
        flat = min(max(row * width + col, 0), last)
        if field[flat] < best:
            best = field[flat]
    return best


@njit(nogil=True)
def _lookup(traj, body_cells, field, width, pad, origin_x, origin_y, res):
    n, steps = traj.shape[0], traj.shape[1]
    clearance = np.empty((n, steps), np.float32)
    inv = 1.0 / res
    last = field.size - 1
    bx, by = body_cells[0], body_cells[1]
    for i in range(n):
        for j in range(steps):
            cx = (traj[i, j, 0] - origin_x) * inv + pad
            cy = (traj[i, j, 1] - origin_y) * inv + pad
            clearance[i, j] = _outline_min(field, width, last, cx, cy, math.cos(traj[i, j, 2]),
                                           math.sin(traj[i, j, 2]), bx, by)
    return clearance


@njit(nogil=True)
def _arcs(x0, y0, yaw0, vs, ws, steps, body_cells, field, width, pad, origin_x, origin_y, res):
    nv, nw, n_steps = vs.size, ws.size, steps.size
    bx, by = body_cells[0], body_cells[1]
    n_body = bx.size
    traj = np.empty((nv * nw, n_steps, 3))
    clearance = np.empty((nv * nw, n_steps), np.float32)
    inv = 1.0 / res
    last = field.size - 1
    c0, s0 = math.cos(yaw0), math.sin(yaw0)
    c_bx, s_by, s_bx, c_by = np.empty(n_body), np.empty(n_body), np.empty(n_body), np.empty(n_body)
    flat = np.empty(n_body, np.int64)
    for iw in range(nw):
        w = ws[iw]
        straight = abs(w) < 1e-6
        for j in range(n_steps):
            t = steps[j]
            yaw = yaw0 + w * t
            s, c = math.sin(yaw), math.cos(yaw)
            for k in range(n_body):
                c_bx[k], s_by[k], s_bx[k], c_by[k] = c * bx[k], s * by[k], s * bx[k], c * by[k]
            for iv in range(nv):
                v = vs[iv]
                if straight:
                    x, y = v * t * c0, v * t * s0
                else:
                    x, y = v / w * (s - s0), -v / w * (c - c0)
                i = iv * nw + iw
                traj[i, j, 0], traj[i, j, 1], traj[i, j, 2] = x + x0, y + y0, yaw
                cx = (x + x0 - origin_x) * inv + pad
                cy = (y + y0 - origin_y) * inv + pad
                for k in range(n_body):
                    col = int(cx + c_bx[k] - s_by[k])
                    row = int(cy + s_bx[k] + c_by[k])
                    flat[k] = min(max(row * width + col, 0), last)
                best = np.float32(np.inf)
                for k in range(n_body):
                    if field[flat[k]] < best:
                        best = field[flat[k]]
                clearance[i, j] = best
    return traj, clearance


@njit(nogil=True)
def _curves(x0, y0, yaw0, kappa, arc_m, body_cells, field, width, pad, origin_x, origin_y, res):
    """Curves of curvature kappa (K,) from (x0, y0, yaw0), poses at arc lengths arc_m (S,) -> (K, S)
    float32 field minimum under the outline."""
    bx, by = body_cells[0], body_cells[1]
    clearance = np.empty((kappa.size, arc_m.size), np.float32)
    inv = 1.0 / res
    last = field.size - 1
    c0, s0 = math.cos(yaw0), math.sin(yaw0)
    for i in range(kappa.size):
        k_i = kappa[i]
        straight = abs(k_i) < 1e-9
        for j in range(arc_m.size):
            yaw = yaw0 + k_i * arc_m[j]
            s, c = math.sin(yaw), math.cos(yaw)
            if straight:
                x, y = arc_m[j] * c0, arc_m[j] * s0
            else:
                x, y = (s - s0) / k_i, -(c - c0) / k_i
            cx = (x + x0 - origin_x) * inv + pad
            cy = (y + y0 - origin_y) * inv + pad
            clearance[i, j] = _outline_min(field, width, last, cx, cy, c, s, bx, by)
    return clearance
