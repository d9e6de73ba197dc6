"""The cells one observation touches, rasterised apart from the grid they will update.

The free-space fan (one OpenCV polygon fill), the beams' own lines (`raycast.draw_beams`) and the
hits, one per cell and winning over free space, are drawn into a window mask and read back as row
runs of missed cells and a list of hit cells. None of it depends on the grid's contents, so a
worker process can do it; only `LogOddsGrid.apply_footprint`, the order-dependent update, cannot.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from mapping import raycast
from mapping.config import GridConfig

SHIFT = 4  # OpenCV sub-pixel bits for polygon and line vertices
_SCALE = float(1 << SHIFT)


class Footprint(NamedTuple):
    """lo_rc, hi_rc : (2,) int64 global (row, col) of the window's first and last cells;
    miss_runs (R, 3) int32 (row, first col, end col) and hit_rc (K, 2) int32 in window cells,
    each cell in one of them at most once; rays and hits: the beams cast and endpoints given."""

    lo_rc: np.ndarray
    hi_rc: np.ndarray
    miss_runs: np.ndarray
    hit_rc: np.ndarray
    rays: int
    hits: int


def rasterise(cfg: GridConfig, sensor_xy: np.ndarray, angles: np.ndarray, free: np.ndarray,
              hit_cells: np.ndarray) -> Footprint:
    """One checked observation (`grid.checked_observation`: sensor (2,), beams (B,), free ranges
    (B,)) with its hits as global cells (H, 2) int64 -> its Footprint."""
    res = cfg.resolution_m
    keep = free > 0
    angles, free = np.mod(angles[keep] + np.pi, 2.0 * np.pi) - np.pi, free[keep]
    order = np.argsort(angles, kind="stable")
    angles, free = angles[order], free[order]
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    ends = sensor_xy + directions * free[:, None]
    hit_cells = np.asarray(hit_cells, np.int64).reshape(-1, 2)

    # 1. The window this observation touches; its rows padded to whole 64-bit words (left
    # blank: every vertex lies inside the window, and the runs stop at its last column).
    lo, hi = raycast.window_cells(sensor_xy, ends, hit_cells, res)
    h, w = (int(v) for v in hi - lo + 1)
    mask = np.zeros((h, (w + 7) // 8), np.uint64).view(np.uint8)

    # 2. Free space: the fan of wedges (each up to the nearer of its two beams) and the beams.
    if angles.size:
        import cv2

        origin_px = (lo[::-1] + 0.5) * res  # world xy of the window's (0, 0) pixel centre
        polygon, ends_px, sensor_px, fill = raycast.fan_pixels(
            sensor_xy, angles, directions, free, origin_px, res, _SCALE, math.radians(cfg.max_beam_gap_deg))
        if fill:
            cv2.fillPoly(mask, [polygon.reshape(-1, 1, 2)], raycast.MISS, cv2.LINE_8, SHIFT)
        raycast.draw_beams(mask, sensor_px, ends_px, SHIFT, raycast.MISS)

    # 3. Hits, one per cell, win over free space.
    if hit_cells.size:
        rc = hit_cells - lo
        if cfg.endpoint_guard_cells > 0:
            import cv2

            hit_mask = np.zeros(mask.shape, dtype=np.uint8)
            hit_mask[rc[:, 0], rc[:, 1]] = 1
            guard = cv2.dilate(hit_mask, np.ones((2 * cfg.endpoint_guard_cells + 1,) * 2, np.uint8))
            mask[guard.view(bool)] = 0
        raycast.mark_hits(mask, rc)
    miss_runs, hit_rc = raycast.mask_runs(mask, w, hit_cells.shape[0])
    return Footprint(lo, hi, miss_runs, hit_rc, int(angles.size), int(hit_cells.shape[0]))
