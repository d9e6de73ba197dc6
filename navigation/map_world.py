"""A world made from a map, for closed-loop runs: its occupied cells (plus temporary round obstacles)
are the obstacles, a planar laser ray-marches them, and their exact distances score collisions.

The LiDAR returns are placed at `return_height_m`, inside the obstacle layer's height band.
"""

from __future__ import annotations

import numpy as np

from datasets.records import OccupancyGrid
from navigation.costmap import distance_to_cells_m


class MapWorld:
    def __init__(self, grid: OccupancyGrid, occupied_threshold: int = 65, beams: int = 360,
                 max_range_m: float = 6.0, sensor_height_m: float = 0.9, return_height_m: float = 0.5):
        self.grid = grid
        self.static = grid.data >= occupied_threshold
        self.beams, self.max_range_m = beams, max_range_m
        self.sensor_height_m, self.return_height_m = sensor_height_m, return_height_m
        self.circles: dict[int, tuple[float, float, float]] = {}
        self._next_id = 0
        self._refresh()

    def _refresh(self) -> None:
        occ = self.static.copy()
        centres = self.grid.grid_to_world(np.stack(np.indices(occ.shape), axis=-1))
        for x, y, r in self.circles.values():  # a handful of temporary obstacles
            occ |= np.hypot(centres[..., 0] - x, centres[..., 1] - y) <= r
        self.occupied = occ
        self._distance = distance_to_cells_m(occ, self.grid.resolution_m)

    def add_static(self, mask: np.ndarray) -> None:
        """Make the cells of `mask` (H, W) bool permanent obstacles of the world (not of its map)."""
        self.static = self.static | mask
        self._refresh()

    def add_circle(self, xy, radius_m: float) -> int:
        self._next_id += 1
        self.circles[self._next_id] = (float(xy[0]), float(xy[1]), float(radius_m))
        self._refresh()
        return self._next_id

    def remove(self, obstacle_id: int) -> None:
        self.circles.pop(obstacle_id, None)
        self._refresh()

    def scan(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x, y, yaw) -> returns (N, 3) in the map frame and the sensor origin (3,)."""
        res = self.grid.resolution_m
        angles = pose[2] + np.linspace(-np.pi, np.pi, self.beams, endpoint=False)
        steps = np.arange(1, int(self.max_range_m / (0.5 * res)) + 1) * (0.5 * res)
        xy = pose[None, None, :2] + steps[None, :, None] * np.stack([np.cos(angles), np.sin(angles)], -1)[:, None, :]
        rc = self.grid.world_to_grid(xy)
        inside = self.grid.inside(rc)
        rc = np.clip(rc, 0, np.array(self.occupied.shape) - 1)
        hit = self.occupied[rc[..., 0], rc[..., 1]] & inside
        has_hit = hit.any(axis=1)
        first = np.argmax(hit, axis=1)
        pts = xy[np.flatnonzero(has_hit), first[has_hit]]
        points = np.column_stack([pts, np.full(pts.shape[0], self.return_height_m)])
        return points, np.array([pose[0], pose[1], self.sensor_height_m])

    def truth_distance(self, points_xy: np.ndarray) -> np.ndarray:
        """(..., 2) -> (...) metres from each point to the nearest obstacle cell's edge (<= 0 inside one)."""
        rc = self.grid.world_to_grid(points_xy)
        inside = self.grid.inside(rc)
        rc = np.clip(rc, 0, np.array(self.occupied.shape) - 1)
        d = self._distance[rc[..., 0], rc[..., 1]] - 0.5 * self.grid.resolution_m
        return np.where(inside & ~self.occupied[rc[..., 0], rc[..., 1]], d, 0.0)
