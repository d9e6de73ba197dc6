"""Build a grid from posed scans: 3D clouds through the height band, or planar laser scans."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from datasets.records import LaserScan2D, OccupancyGrid
from mapping.beams import project_scan_fast
from mapping.config import MappingConfig
from mapping.footprint import Footprint, rasterise
from mapping.grid import LogOddsGrid, checked_observation


class CloudObservation(NamedTuple):
    """One projected 3D scan as the grid takes it: the cells it touches (its virtual scan's
    fan, beams and obstacle points, rasterised) and n_points of the scan."""

    footprint: Footprint
    n_points: int


class MapBuilder:
    """Accumulates observations into one LogOddsGrid; `grid()` exports the trinary map."""

    def __init__(self, config: MappingConfig | None = None, frame: str = "odom"):
        self.config = config or MappingConfig()
        self.log_odds = LogOddsGrid(self.config.grid, frame)
        self.scans = 0
        self.points = 0
        self.clouds = 0

    def add_cloud(self, points_world: np.ndarray, T_world_sensor: np.ndarray, T_world_base: np.ndarray) -> None:
        """One deskewed 3D scan, points (N, 3) already in the world frame; the sensor origin and
        base_link pose (4, 4) are in the same frame."""
        self.add_observation(self.observe_cloud(points_world, T_world_sensor, T_world_base))

    def observe_cloud(self, points_world: np.ndarray, T_world_sensor: np.ndarray,
                      T_world_base: np.ndarray) -> CloudObservation:
        """The projection of one 3D scan (as `add_cloud`) down to the cells it touches, without
        touching the grid: all of the work but the update, which a worker process can do."""
        cfg = self.config
        base = np.asarray(T_world_base, dtype=np.float64)
        ground_under_robot = base[:3, 3] - base[:3, 2] * cfg.projection.base_height_m
        projected = project_scan_fast(points_world, np.asarray(T_world_sensor)[:3, 3], ground_under_robot,
                                      cfg.projection, cfg.grid)
        sensor, angles, free, hits = checked_observation(projected.sensor_xy, projected.angles_rad,
                                                         projected.free_ranges_m, projected.obstacles_xy,
                                                         cfg.grid.max_free_range_m)
        footprint = rasterise(cfg.grid, sensor, angles, free, self.log_odds.global_cells(hits))
        return CloudObservation(footprint, int(np.asarray(points_world).shape[0]))

    def add_observation(self, observation: CloudObservation) -> None:
        """Integrate one `observe_cloud` result (in scan order: the grid is order-dependent)."""
        self.log_odds.apply_footprint(observation.footprint, self.config.projection.miss_log_odds)
        self.scans += 1
        self.clouds += 1
        self.points += observation.n_points

    def add_laser_scan(self, scan: LaserScan2D, T_world_sensor: np.ndarray) -> None:
        """One planar scan at the sensor pose (4, 4)."""
        self.log_odds.insert_laser_scan(scan, T_world_sensor)
        self.scans += 1
        self.points += int(scan.ranges_m.shape[0])

    def _min_hit_share(self) -> float:
        """The export's hit-share rule: the projection's as soon as one 3D cloud went in."""
        cfg = self.config
        return max(cfg.grid.min_hit_share, cfg.projection.min_hit_share) if self.clouds else cfg.grid.min_hit_share

    def grid(self) -> OccupancyGrid:
        return self.log_odds.to_occupancy_grid(min_hit_share=self._min_hit_share())

    def hit_counts(self) -> np.ndarray:
        """(H, W) uint16 observations that hit each cell of `grid()` (cleanup protects supported cells)."""
        return self.log_odds.hit_counts()

    def weak_cells(self) -> np.ndarray:
        """(H, W) bool cells of `grid()` occupied through the hit-share rule alone."""
        return self.log_odds.weak_cells(min_hit_share=self._min_hit_share())

    def finish(self) -> tuple[OccupancyGrid, np.ndarray, np.ndarray]:
        """`grid()`, `hit_counts()` and `weak_cells()` in one pass, the grid's cells then released
        (the builder's last use: what follows holds the map, not the grid as well)."""
        return self.log_odds.export(min_hit_share=self._min_hit_share(), release=True)
