"""The two costmaps navigation keeps: the global one over the whole map, the rolling local one.

Both are static layer + obstacle layer, then inflation; the local costmap is a window around the
robot, aligned with the global cells (outside the map counts as unknown).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_dilation

from datasets.records import OccupancyGrid
from navigation.config import CostmapConfig, FootprintConfig
from navigation.costmap import Costmap, inflate, static_layer
from navigation.obstacle_layer import ObstacleLayer


class LayeredCostmap:
    """The static layer of a map plus an obstacle layer on the same cells."""

    def __init__(self, grid: OccupancyGrid, config: CostmapConfig, footprint: FootprintConfig,
                 inflation_radius_m: float | None = None):
        self.config = config
        self.footprint = footprint
        self.inflation_radius_m = config.inflation_radius_m if inflation_radius_m is None else inflation_radius_m
        self.static_lethal, self.unknown, self.origin_xy, self.resolution_m = static_layer(
            grid, config.occupied_threshold, config.resolution_m)
        self.frame = grid.frame
        self.obstacles = ObstacleLayer(self.static_lethal.shape, self.resolution_m, self.origin_xy, config)

    @property
    def lethal(self) -> np.ndarray:
        return self.static_lethal | self.obstacles.marks

    def _inflate(self, lethal, unknown, origin_xy) -> Costmap:
        return inflate(lethal, unknown, self.resolution_m, self.footprint.inscribed_radius_m,
                       self.inflation_radius_m, self.config.cost_scaling_factor, origin_xy, self.frame)

    def global_costmap(self) -> Costmap:
        return self._inflate(self.lethal, self.unknown & ~self.obstacles.marks, self.origin_xy)

    def surface_costmap(self) -> Costmap:
        """The global costmap less the obstacle layer's marks beside a static obstacle cell: the map
        marks the cells whose centres lie in an obstacle, a return on its surface lands in the cell
        beyond as often, so the first scan widens each mapped trunk by a cell that no obstacle fills.
        Marks apart from the map's obstacles (something new) count as in `global_costmap`."""
        beside = binary_dilation(self.static_lethal, np.ones((3, 3), bool))
        marks = self.obstacles.marks & ~beside
        return self._inflate(self.static_lethal | marks, self.unknown & ~marks, self.origin_xy)

    def local_costmap(self, center_xy) -> Costmap:
        """The rolling window (local_size_m square) centred on `center_xy`, on the global cells."""
        res = self.resolution_m
        n = int(round(self.config.local_size_m / res))
        center_rc = OccupancyGrid.world_to_grid(self, np.asarray(center_xy, dtype=np.float64))
        r0, c0 = int(center_rc[0]) - n // 2, int(center_rc[1]) - n // 2
        h, w = self.static_lethal.shape
        lethal = np.zeros((n, n), dtype=bool)
        unknown = np.ones((n, n), dtype=bool)
        rs, re = max(r0, 0), min(r0 + n, h)
        cs, ce = max(c0, 0), min(c0 + n, w)
        if rs < re and cs < ce:
            lethal[rs - r0:re - r0, cs - c0:ce - c0] = self.lethal[rs:re, cs:ce]
            unknown[rs - r0:re - r0, cs - c0:ce - c0] = self.unknown[rs:re, cs:ce] & ~self.obstacles.marks[rs:re, cs:ce]
        origin = (self.origin_xy[0] + c0 * res, self.origin_xy[1] + r0 * res)
        return self._inflate(lethal, unknown, origin)


def costmap_from_grid(grid: OccupancyGrid, config: CostmapConfig | None = None,
                      footprint: FootprintConfig | None = None) -> Costmap:
    """The inflated global costmap of a map alone (no sensor data)."""
    layered = LayeredCostmap(grid, config or CostmapConfig(), footprint or FootprintConfig())
    return layered.global_costmap()
