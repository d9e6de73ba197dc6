"""A world made from a map, for closed-loop runs: its occupied cells (plus temporary round obstacles)
are the obstacles, a planar laser ray-marches them, and their exact distances score collisions.
`MapRobot` drives a plant in it: the loop's robot (plant, wheel odometry, laser; truth for scoring).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from datasets.numba_cache import njit
from datasets.records import LaserScan2D, OccupancyGrid, WheelOdometry
from navigation.costmap import distance_to_cells_m
from navigation.footprint import distance_to_cells_m as polygon_to_cells_m


class MapWorld:
    def __init__(self, grid: OccupancyGrid, occupied_threshold: int = 65, beams: int = 360,
                 max_range_m: float = 30.0, range_noise_m: float = 0.02, seed: int = 0):
        self.grid = grid
        self.static = grid.data >= occupied_threshold
        self.beams, self.max_range_m, self.range_noise_m = beams, max_range_m, range_noise_m
        self.rng = np.random.default_rng([seed, 11])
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

    def scan(self, pose: np.ndarray) -> LaserScan2D:
        """A planar laser at base_link of the true pose (x, y, yaw): `beams` beams over 360 deg, in
        base_link, inf where nothing lies within max_range_m; range noise of range_noise_m (1 sigma)."""
        res = self.grid.resolution_m
        increment = 2 * np.pi / self.beams
        beam_angles = -np.pi + increment * np.arange(self.beams)
        unit = np.column_stack([np.cos(pose[2] + beam_angles), np.sin(pose[2] + beam_angles)])
        # the step's arithmetic in the distance field's own precision (float32), as numpy's was
        ranges, hit = _march(pose[:2], unit, self.occupied, self._distance, self.grid.origin_xy[0], self.grid.origin_xy[1],
                             res, self._distance.dtype.type(1.415 * res), self._distance.dtype.type(0.5 * res),
                             self.max_range_m)
        ranges = np.where(hit, ranges, np.inf) + self.rng.normal(0.0, self.range_noise_m, self.beams)
        return LaserScan2D(0, float(beam_angles[0]), float(increment), ranges, 0.1, self.max_range_m, "base_link")

    def truth_distance(self, points_xy: np.ndarray) -> np.ndarray:
        """(..., 2) -> (...) metres from each point to the nearest obstacle cell's edge (<= 0 inside one)."""
        rc = self.grid.world_to_grid(points_xy)
        inside = self.grid.inside(rc)
        rc = np.clip(rc, 0, np.array(self.occupied.shape) - 1)
        d = self._distance[rc[..., 0], rc[..., 1]] - 0.5 * self.grid.resolution_m
        return np.where(inside & ~self.occupied[rc[..., 0], rc[..., 1]], d, 0.0)

    def polygon_distance(self, polygon_xy: np.ndarray, reach_m: float = 1.0) -> float:
        """The exact distance (m) from a convex polygon (V, 2), counter-clockwise, to the nearest
        obstacle cell's square (0 when they overlap), at most reach_m: `truth_distance` rounds to
        the cells, this does not."""
        rc = self.grid.world_to_grid(np.array([polygon_xy.min(axis=0) - reach_m, polygon_xy.max(axis=0) + reach_m]))
        (r0, c0), (r1, c1) = np.maximum(rc[0], 0), np.minimum(rc[1] + 1, self.occupied.shape)
        rows, cols = np.nonzero(self.occupied[r0:r1, c0:c1])
        if rows.size == 0:
            return float(reach_m)
        centres = self.grid.grid_to_world(np.column_stack([rows + r0, cols + c0]))
        return float(min(polygon_to_cells_m(polygon_xy, centres, 0.5 * self.grid.resolution_m).min(), reach_m))


@njit(nogil=True)
def _march(xy, unit, occupied, distance, origin_x, origin_y, res, margin, least_step, max_range_m):
    """Each beam (B, 2 unit vectors) marched from xy (2,) over the grid's cells -> (ranges (B,), hit
    (B,) bool). Sphere tracing on the distance field: a sample whose cell centre lies d from the
    nearest occupied centre has no occupied cell within d - sqrt(2) res (margin); below that,
    half-cell steps (least_step). One compiled pass per beam: stepping all beams together in numpy
    cost a dozen array operations a step, some 70 steps a scan. A sample's cell is
    OccupancyGrid.world_to_grid's."""
    h, w = occupied.shape
    n = unit.shape[0]
    ranges = np.full(n, 0.5 * res)
    hit = np.zeros(n, np.bool_)
    for b in range(n):
        r = ranges[b]
        while True:
            col = int(np.floor((xy[0] + r * unit[b, 0] - origin_x) / res))
            row = int(np.floor((xy[1] + r * unit[b, 1] - origin_y) / res))
            inside = 0 <= row < h and 0 <= col < w
            rr, cc = min(max(row, 0), h - 1), min(max(col, 0), w - 1)
            if inside and occupied[rr, cc]:
                hit[b] = True
                break
            r += max(distance[rr, cc] - margin, least_step)
            if not inside or not r <= max_range_m:
                break
        ranges[b] = r
    return ranges, hit


class MapRobot:
    """A plant in a MapWorld, as the closed loop sees it: `step`, `wheel_odometry()`, `scan()` ->
    (LaserScan2D in base_link, T_base_sensor (4, 4)); and, for scoring only, `true_pose()`,
    `true_velocity()`, `truth_distance(points_xy)`.

    The plant has `step(v, omega, dt)` and `state` (x_m, y_m, yaw_rad, v_mps, omega_radps, and t_s
    where it keeps time); its `wheel_odometry()` is used when it has one (the simulator's, with its
    drift), else the odometry is exact (the true motion since the start)."""

    def __init__(self, world: MapWorld, plant):
        self.world, self.plant = world, plant
        self._start = self.true_pose()
        self._t_s = 0.0

    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> None:
        self.plant.step(v_cmd, omega_cmd, dt)
        self._t_s += dt

    def _stamp_ns(self) -> int:
        return int(round(getattr(self.plant.state, "t_s", self._t_s) * 1e9))

    def wheel_odometry(self) -> WheelOdometry:
        if hasattr(self.plant, "wheel_odometry"):
            return self.plant.wheel_odometry()
        x0, y0, yaw0 = self._start
        x, y, yaw = self.true_pose()
        c, s = np.cos(yaw0), np.sin(yaw0)
        dx, dy, dyaw = c * (x - x0) + s * (y - y0), -s * (x - x0) + c * (y - y0), yaw - yaw0
        T = np.eye(4)
        T[:2, :2] = [[np.cos(dyaw), -np.sin(dyaw)], [np.sin(dyaw), np.cos(dyaw)]]
        T[:2, 3] = dx, dy
        v, w = self.true_velocity()
        return WheelOdometry(self._stamp_ns(), T, [v, 0.0, 0.0], [0.0, 0.0, w])

    def scan(self) -> tuple[LaserScan2D, np.ndarray]:
        return dataclasses.replace(self.world.scan(self.true_pose()), stamp_ns=self._stamp_ns()), np.eye(4)

    def true_pose(self) -> np.ndarray:
        s = self.plant.state
        return np.array([s.x_m, s.y_m, s.yaw_rad])

    def true_velocity(self) -> tuple[float, float]:
        s = self.plant.state
        return float(s.v_mps), float(s.omega_radps)

    def truth_distance(self, points_xy: np.ndarray) -> np.ndarray:
        return self.world.truth_distance(points_xy)
