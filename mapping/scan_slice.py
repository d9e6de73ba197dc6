"""A 3D LiDAR sweep -> one planar scan of the obstacle band, for localisation against a 2D map.

The band and the local ground are those the map was built with (`projection.classify_band`): a
point counts when it lies `min_height_m`..`max_height_m` above the ground estimated from this very
sweep, so slopes and bumps that the map ignored do not show up as walls in the slice either. Each
azimuth bin keeps its nearest band point; bins without one are no-return beams (inf).

The slice is a planar scan in a virtual sensor frame on the base plane: the LiDAR's x, y in
base_link, axes parallel to base_link's (`T_base_slice`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from datasets.records import LaserScan2D
from mapping.config import ProjectionConfig
from mapping.errors import MappingError
from mapping.projection import classify_band


@njit(cache=True)
def _nearest_per_bin(bins, ranges_m, n_bins):
    """(n_bins,) the smallest range per bin, inf where none (np.minimum.at, without its overhead)."""
    out = np.full(n_bins, np.inf)
    for k in range(bins.shape[0]):
        if ranges_m[k] < out[bins[k]]:
            out[bins[k]] = ranges_m[k]
    return out


class SlicedScan(NamedTuple):
    """scan : the planar scan (ranges in its own frame); T_base_slice : (4, 4) where that frame
    sits in base_link; band_points : how many points of the sweep fell into the band."""

    scan: LaserScan2D
    T_base_slice: np.ndarray
    band_points: int


def slice_sweep(points_base: np.ndarray, T_base_lidar: np.ndarray, stamp_ns: int, cfg: ProjectionConfig,
                bin_deg: float = 1.0, range_max_m: float = 25.0, frame: str = "lidar_slice") -> SlicedScan:
    """One deskewed sweep, points (N, 3) in base_link at the slice time -> the planar scan.

    T_base_lidar : (4, 4) the LiDAR mounting (its origin is the slice's origin).
    The ground under the robot is `cfg.base_height_m` below base_link.
    """
    if not bin_deg > 0:
        raise MappingError(f"slice bin_deg must be positive, got {bin_deg}")
    points = np.asarray(points_base, dtype=np.float64).reshape(-1, 3)
    finite = np.isfinite(points.sum(axis=1))   # a NaN or inf coordinate makes the sum non-finite
    if not finite.all():
        points = points[finite]
    if points.shape[0] == 0:
        raise MappingError("empty sweep: no finite points to slice")
    sensor = np.array([T_base_lidar[0, 3], T_base_lidar[1, 3], T_base_lidar[2, 3]], dtype=np.float64)
    robot_ground = np.array([0.0, 0.0, -cfg.base_height_m])
    band = classify_band(points, sensor, robot_ground, cfg, range_max_m)

    n_bins = int(round(360.0 / bin_deg))
    bin_rad = 2.0 * math.pi / n_bins
    bins = np.minimum(((band.azimuth_rad[band.obstacle] + math.pi) / bin_rad).astype(np.int64), n_bins - 1)
    ranges = _nearest_per_bin(bins, band.ranges_m[band.obstacle], n_bins)
    scan = LaserScan2D(int(stamp_ns), -math.pi + 0.5 * bin_rad, bin_rad, ranges, cfg.min_range_m, range_max_m, frame)
    T_base_slice = np.eye(4)
    T_base_slice[:2, 3] = sensor[:2]
    return SlicedScan(scan, T_base_slice, int(band.obstacle.sum()))
