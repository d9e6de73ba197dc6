"""A classified 3D scan condensed into a virtual planar scan, in one compiled pass over its points.

The same numbers as `projection.project_scan` (one beam per azimuth bin: the nearest obstacle,
else the farthest ground return, else a beam without return where the bin has no point at all;
checked to the bit in the tests), without its scattered `ufunc.at` updates.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mapping.config import GridConfig, ProjectionConfig
from mapping.errors import MappingError
from mapping.projection import ProjectedScan, classify_band


@njit(cache=True, nogil=True)
def _all_finite(points):
    for v in points.ravel():
        if not np.isfinite(v):
            return False
    return True


@njit(cache=True, nogil=True)
def _condense(points, ranges_m, azimuth_rad, obstacle, ground_return, n_bins, bin_rad, resolution_m,
              no_return_clear_m):
    """-> free range (n_bins,) of each bin's virtual beam, obstacle points' xy (M, 2), M, ground returns."""
    nearest = np.full(n_bins, np.inf)
    farthest = np.zeros(n_bins)
    any_point = np.zeros(n_bins, np.bool_)
    obstacles_xy = np.empty((points.shape[0], 2))
    n_obstacle = n_ground = 0
    for i in range(ranges_m.shape[0]):
        b = min(int((azimuth_rad[i] + math.pi) / bin_rad), n_bins - 1)
        any_point[b] = True
        if obstacle[i]:
            nearest[b] = min(nearest[b], ranges_m[i])
            obstacles_xy[n_obstacle, 0] = points[i, 0]
            obstacles_xy[n_obstacle, 1] = points[i, 1]
            n_obstacle += 1
        if ground_return[i]:
            farthest[b] = max(farthest[b], ranges_m[i])
            n_ground += 1
    free = np.empty(n_bins)
    for b in range(n_bins):
        if np.isfinite(nearest[b]):
            free[b] = nearest[b] - resolution_m
        elif farthest[b] > 0:
            free[b] = farthest[b]
        elif any_point[b]:
            free[b] = 0.0
        else:
            free[b] = no_return_clear_m
    return free, obstacles_xy[:n_obstacle].copy(), n_obstacle, n_ground


def project_scan_fast(points_xyz: np.ndarray, sensor_xyz: np.ndarray, robot_ground_xyz: np.ndarray,
                      cfg: ProjectionConfig, grid_cfg: GridConfig) -> ProjectedScan:
    """`projection.project_scan`: one deskewed scan (N, 3) in the world frame, the LiDAR origin
    (3,) and the ground under the robot (3,) -> ProjectedScan."""
    points = np.ascontiguousarray(points_xyz, dtype=np.float64).reshape(-1, 3)
    if not _all_finite(points):
        points = points[np.isfinite(points).all(axis=1)]
    if points.shape[0] == 0:
        raise MappingError("empty scan: no finite points to project")
    sensor = np.asarray(sensor_xyz, dtype=np.float64).reshape(3)
    band = classify_band(points, sensor, robot_ground_xyz, cfg, grid_cfg.max_range_m)
    n_bins = int(math.ceil(360.0 / cfg.azimuth_bin_deg))
    bin_rad = 2.0 * math.pi / n_bins
    free, obstacles_xy, n_obstacle, n_ground = _condense(
        points, band.ranges_m, band.azimuth_rad, band.obstacle, band.ground_return, n_bins, bin_rad,
        grid_cfg.resolution_m, grid_cfg.no_return_clear_m)
    angles = (np.arange(n_bins) + 0.5) * bin_rad - math.pi
    return ProjectedScan(sensor[:2].copy(), angles, free, obstacles_xy, n_ground, n_obstacle,
                         int(points.shape[0]) - n_obstacle - n_ground)
