"""Costmaps with ROS costmap_2d semantics: a static layer, an obstacle layer, inflation.

Costs: 0 free, 1..252 inflated, 253 inscribed (the robot's centre here means its inscribed circle
touches an obstacle), 254 lethal, 255 unknown. Inflation follows costmap_2d's law, with d the
distance between cell centres: 254 at d = 0, 253 for d <= r_inscribed, and
floor(252 exp(-k (d - r_inscribed))) out to the inflation radius (rounded up to whole cells, as
costmap_2d's `cellDistance` does), 0 beyond, even inside r_inscribed when the inflation radius is
smaller. An unknown cell keeps 255 unless inflation makes it
inscribed or lethal (costmap_2d with inflate_unknown false).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from datasets.records import OccupancyGrid

FREE, INSCRIBED, LETHAL, UNKNOWN = 0, 253, 254, 255
MAX_INFLATED = 252


@dataclass(frozen=True)
class Costmap:
    """cost : (H, W) uint8, row 0 at the lowest y (the OccupancyGrid convention).
    distance_m : (H, W) float32, from each cell centre to the nearest lethal or unknown cell centre."""

    cost: np.ndarray
    distance_m: np.ndarray
    resolution_m: float
    origin_xy: tuple[float, float] = (0.0, 0.0)
    frame: str = "map"
    inscribed_radius_m: float = 0.0
    inflation_radius_m: float = 0.0
    cost_scaling_factor: float = 3.0

    @property
    def shape(self) -> tuple[int, int]:
        return self.cost.shape

    # Coordinates convert through the records' own functions (the one place that converts).
    def world_to_grid(self, xy: np.ndarray) -> np.ndarray:
        return OccupancyGrid.world_to_grid(self, xy)

    def grid_to_world(self, rc: np.ndarray) -> np.ndarray:
        return OccupancyGrid.grid_to_world(self, rc)

    def inside(self, rc: np.ndarray) -> np.ndarray:
        rc = np.asarray(rc)
        h, w = self.cost.shape
        return (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)

    def cost_of_clearance(self, clearance_m: np.ndarray) -> np.ndarray:
        """(...,) footprint clearance (m) -> (...,) uint8: the inflated cost of a cell that far beyond
        the inscribed radius (the inflation law at r_inscribed + clearance). For the sides of the
        footprint it is the cost under its centre; at its corners it is what the centre cost misses."""
        return inflation_cost(self.inscribed_radius_m + np.maximum(clearance_m, 0.0), self.resolution_m,
                              self.inscribed_radius_m, self.inflation_radius_m, self.cost_scaling_factor)

    def cost_at(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) metres -> (...,) uint8 cost; UNKNOWN outside the map."""
        rc = self.world_to_grid(xy)
        ok = self.inside(rc)
        out = np.full(rc.shape[:-1], UNKNOWN, dtype=np.uint8)
        out[ok] = self.cost[rc[ok][:, 0], rc[ok][:, 1]]
        return out

    def distance_at(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) metres -> (...,) metres to the nearest obstacle cell centre; 0 outside the map."""
        rc = self.world_to_grid(xy)
        ok = self.inside(rc)
        out = np.zeros(rc.shape[:-1], dtype=np.float32)
        out[ok] = self.distance_m[rc[ok][:, 0], rc[ok][:, 1]]
        return out


def distance_to_cells_m(mask: np.ndarray, resolution_m: float) -> np.ndarray:
    """(H, W) bool -> (H, W) float32 exact Euclidean distance from each cell centre to the nearest True
    cell centre, in metres (inf when the mask is empty)."""
    if not mask.any():
        return np.full(mask.shape, np.inf, dtype=np.float32)
    free = np.ascontiguousarray(~mask, dtype=np.uint8)
    return cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * np.float32(resolution_m)


def inflation_cost(distance_m: np.ndarray, resolution_m: float, inscribed_radius_m: float,
                   inflation_radius_m: float, cost_scaling_factor: float) -> np.ndarray:
    """(...) distance to the nearest lethal cell centre -> (...) uint8 costmap_2d inflation cost."""
    d = np.asarray(distance_m, dtype=np.float64)
    tol = 1e-4 * resolution_m  # distances arrive as float32 multiples of the resolution
    reach_m = math.ceil(inflation_radius_m / resolution_m - 1e-6) * resolution_m
    decay = MAX_INFLATED * np.exp(-cost_scaling_factor * (d - inscribed_radius_m))
    cost = np.where(d <= inscribed_radius_m + tol, INSCRIBED, np.floor(np.minimum(decay, MAX_INFLATED)))
    cost = np.where(d <= tol, LETHAL, cost)
    # Nothing beyond the inflation radius, even inside the inscribed radius when the inflation
    # radius is the smaller: costmap_2d never visits those cells (the paper's 0.3 m collisions).
    return np.where(d <= reach_m + tol, cost, 0.0).astype(np.uint8)


def inflate(lethal: np.ndarray, unknown: np.ndarray, resolution_m: float, inscribed_radius_m: float,
            inflation_radius_m: float, cost_scaling_factor: float, origin_xy=(0.0, 0.0),
            frame: str = "map") -> Costmap:
    """Lethal and unknown masks (H, W) bool -> the inflated Costmap."""
    lethal_distance = distance_to_cells_m(lethal, resolution_m)
    cost = inflation_cost(lethal_distance, resolution_m, inscribed_radius_m, inflation_radius_m,
                          cost_scaling_factor)
    cost = np.where(unknown & (cost < INSCRIBED), UNKNOWN, cost).astype(np.uint8)
    distance = distance_to_cells_m(lethal | unknown, resolution_m)
    return Costmap(cost, distance, float(resolution_m), (float(origin_xy[0]), float(origin_xy[1])), frame,
                   float(inscribed_radius_m), float(inflation_radius_m), float(cost_scaling_factor))


def static_layer(grid: OccupancyGrid, occupied_threshold: int, resolution_m: float | None = None):
    """An OccupancyGrid -> (lethal, unknown) (H, W) bool masks, resampled (nearest cell) to
    `resolution_m` when given and different from the map's. Returns (lethal, unknown, origin_xy, res)."""
    data = grid.data
    res = grid.resolution_m if resolution_m is None else float(resolution_m)
    if not math.isclose(res, grid.resolution_m, rel_tol=1e-9):
        h, w = data.shape
        rows = int(round(h * grid.resolution_m / res))
        cols = int(round(w * grid.resolution_m / res))
        src_r = np.minimum(((np.arange(rows) + 0.5) * res / grid.resolution_m).astype(int), h - 1)
        src_c = np.minimum(((np.arange(cols) + 0.5) * res / grid.resolution_m).astype(int), w - 1)
        data = data[src_r[:, None], src_c[None, :]]
    lethal = data >= occupied_threshold
    unknown = data < 0
    return lethal, unknown, grid.origin_xy, res
