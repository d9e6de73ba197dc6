"""A 3D LiDAR sweep -> one planar scan of the obstacle band, for localisation against a 2D map.

The band and the local ground are those the map was built with (`projection.classify_band`,
through `band_obstacles`, which gives its obstacle points without ranging every point): a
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
from mapping.projection import band_obstacles, finite_rows


@njit(cache=True, nogil=True)
def _offsets_and_ranges(points, index, sx, sy):
    """The points `index`: their offsets from (sx, sy) and planar ranges (np.hypot's), (M,) each."""
    dx, dy, ranges = np.empty(index.shape[0]), np.empty(index.shape[0]), np.empty(index.shape[0])
    for k in range(index.shape[0]):
        dx[k] = points[index[k], 0] - sx
        dy[k] = points[index[k], 1] - sy
        ranges[k] = math.hypot(dx[k], dy[k])
    return dx, dy, ranges


@njit(cache=True, nogil=True)
def _nearest_per_bin(azimuth_rad, ranges_m, n_bins, bin_rad):
    """(n_bins,) the smallest range per azimuth bin, inf where none (np.minimum.at, without its overhead)."""
    out = np.full(n_bins, np.inf)
    for k in range(azimuth_rad.shape[0]):
        b = min(int((azimuth_rad[k] + math.pi) / bin_rad), n_bins - 1)
        if ranges_m[k] < out[b]:
            out[b] = ranges_m[k]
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
    points = np.ascontiguousarray(points_base, dtype=np.float64).reshape(-1, 3)
    finite = finite_rows(points)
    if not finite.all():
        points = points[finite]
    if points.shape[0] == 0:
        raise MappingError("empty sweep: no finite points to slice")
    sensor = np.array([T_base_lidar[0, 3], T_base_lidar[1, 3], T_base_lidar[2, 3]], dtype=np.float64)
    robot_ground = np.array([0.0, 0.0, -cfg.base_height_m])
    band = band_obstacles(points, sensor, robot_ground, cfg, range_max_m)

    n_bins = int(round(360.0 / bin_deg))
    bin_rad = 2.0 * math.pi / n_bins
    dx, dy, band_ranges = _offsets_and_ranges(points, band, sensor[0], sensor[1])
    # numpy's arctan2, as classify_band's azimuths (libm's atan2 differs from its SIMD one in the last bit)
    ranges = _nearest_per_bin(np.arctan2(dy, dx), band_ranges, n_bins, bin_rad)
    scan = LaserScan2D(int(stamp_ns), -math.pi + 0.5 * bin_rad, bin_rad, ranges, cfg.min_range_m, range_max_m, frame)
    T_base_slice = np.eye(4)
    T_base_slice[:2, 3] = sensor[:2]
    return SlicedScan(scan, T_base_slice, int(band.shape[0]))
