"""The obstacle layer: marks from sensor returns, cleared by ray tracing (costmap_2d's ObstacleLayer).

Returns between min and max obstacle height mark their cell when closer than obstacle_range; the
cells a beam passed through, out to raytrace_range, are cleared. The layer lives on the global
grid's cells, so the rolling local costmap is a crop of it.
"""

from __future__ import annotations

import numpy as np

from datasets.numba_cache import njit
from datasets.records import OccupancyGrid
from navigation.config import CostmapConfig


class ObstacleLayer:
    """marks : (H, W) bool, on the cells of a grid with `resolution_m` and `origin_xy`."""

    def __init__(self, shape: tuple[int, int], resolution_m: float, origin_xy, config: CostmapConfig):
        self.marks = np.zeros(shape, dtype=bool)
        self.resolution_m = float(resolution_m)
        self.origin_xy = (float(origin_xy[0]), float(origin_xy[1]))
        self.config = config

    def _cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rc = OccupancyGrid.world_to_grid(self, xy)
        h, w = self.marks.shape
        ok = (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)
        return rc, ok

    def update(self, points_xyz: np.ndarray, sensor_xyz: np.ndarray) -> None:
        """Points (N, 3) in the map frame (z above the ground), sensor origin (3,) in the map frame."""
        points = np.asarray(points_xyz, dtype=np.float64).reshape(-1, 3)
        z = points[:, 2]
        band = (z >= self.config.min_obstacle_height_m) & (z <= self.config.max_obstacle_height_m)
        self.update_xy(points[band, :2], np.asarray(sensor_xyz, dtype=np.float64)[:2])

    def update_xy(self, points_xy: np.ndarray, sensor_xy: np.ndarray) -> None:
        """Planar returns (N, 2) in the map frame (already in the height band), sensor origin (2,)."""
        points = np.asarray(points_xy, dtype=np.float64).reshape(-1, 2)
        if points.shape[0] == 0:
            return
        # One return per cell is enough: rays to the same cell clear the same cells.
        rc, _ = self._cells(points)
        _, first = np.unique(rc, axis=0, return_index=True)
        points = points[first]
        offsets = points - sensor_xy
        ranges = np.hypot(offsets[:, 0], offsets[:, 1])
        self._clear(sensor_xy, offsets, ranges)
        near = ranges < self.config.obstacle_range_m
        rc, ok = self._cells(points[near])
        self.marks[rc[ok, 0], rc[ok, 1]] = True

    def _clear(self, sensor_xy: np.ndarray, offsets: np.ndarray, ranges: np.ndarray) -> None:
        res = self.resolution_m
        reach = np.minimum(ranges, self.config.raytrace_range_m) - res  # stop short of the hit cell
        n_steps = int(np.ceil(max(reach.max(), 0.0) / (0.5 * res))) + 1
        if n_steps <= 1:
            return
        dist = np.arange(n_steps) * (0.5 * res)  # (S,)
        unit = offsets / np.maximum(ranges, 1e-9)[:, None]  # (N, 2)
        _clear_rays(self.marks, float(sensor_xy[0]), float(sensor_xy[1]), unit, reach, dist, *self.origin_xy, res)


@njit(nogil=True)
def _clear_rays(marks, sensor_x, sensor_y, unit, reach, dist, origin_x, origin_y, res):
    """Unmark the cells (OccupancyGrid.world_to_grid's) of the samples at `dist` (S,) ascending
    along each ray (N, 2 unit vectors) from the sensor, up to its `reach` (N,). One compiled pass
    per ray instead of (N, S, 2) samples and their cells as numpy temporaries."""
    h, w = marks.shape
    for n in range(unit.shape[0]):
        for k in range(dist.shape[0]):
            if not dist[k] <= reach[n]:
                break
            col = int(np.floor((sensor_x + unit[n, 0] * dist[k] - origin_x) / res))
            row = int(np.floor((sensor_y + unit[n, 1] * dist[k] - origin_y) / res))
            if 0 <= row < h and 0 <= col < w:
                marks[row, col] = False
