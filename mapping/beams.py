"""A classified 3D scan condensed into a virtual planar scan, in one compiled pass over its points.

The same numbers as `projection.project_scan` (one beam per azimuth bin: the nearest obstacle,
else the farthest ground return, else a beam without return where the bin has no point at all;
checked to the bit in the tests), without its scattered `ufunc.at` updates, its per-point class
arrays or the planar range of points that are neither obstacle nor ground.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mapping.config import GridConfig, ProjectionConfig
from mapping.errors import MappingError
from mapping.projection import ProjectedScan, in_range_heights


@njit(cache=True, nogil=True)
def _all_finite(points):
    for v in points.ravel():
        if not np.isfinite(v):
            return False
    return True


@njit(cache=True, nogil=True)
def _condense(points, sx, sy, azimuth_rad, in_range, height, min_height_m, max_height_m, ground_tolerance_m,
              n_bins, bin_rad, resolution_m, no_return_clear_m):
    """-> free range (n_bins,) of each bin's virtual beam, obstacle points' xy (M, 2), M, ground
    returns. The planar range (`classify_band`'s hypot, the costly part) only of the points that
    need it: those in the obstacle band or below the ground tolerance."""
    nearest = np.full(n_bins, np.inf)
    farthest = np.zeros(n_bins)
    any_point = np.zeros(n_bins, np.bool_)
    for i in range(azimuth_rad.shape[0]):
        any_point[min(int((azimuth_rad[i] + math.pi) / bin_rad), n_bins - 1)] = True
    obstacles_xy = np.empty((in_range.shape[0], 2))
    n_obstacle = n_ground = 0
    for k in range(in_range.shape[0]):
        obstacle = height[k] >= min_height_m and height[k] <= max_height_m
        ground_return = height[k] < ground_tolerance_m
        if not (obstacle or ground_return):
            continue
        i = in_range[k]
        b = min(int((azimuth_rad[i] + math.pi) / bin_rad), n_bins - 1)
        r = math.hypot(points[i, 0] - sx, points[i, 1] - sy)
        if obstacle:
            nearest[b] = min(nearest[b], r)
            obstacles_xy[n_obstacle, 0] = points[i, 0]
            obstacles_xy[n_obstacle, 1] = points[i, 1]
            n_obstacle += 1
        if ground_return:
            farthest[b] = max(farthest[b], r)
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
    sx, sy = float(sensor[0]), float(sensor[1])
    in_range, height = in_range_heights(points, sensor, robot_ground_xyz, cfg, grid_cfg.max_range_m)
    # numpy's arctan2 (SIMD where the CPU has it), as classify_band's azimuths: libm's differs in the last bit
    azimuth = np.arctan2(points[:, 1] - sy, points[:, 0] - sx)
    n_bins = int(math.ceil(360.0 / cfg.azimuth_bin_deg))
    bin_rad = 2.0 * math.pi / n_bins
    free, obstacles_xy, n_obstacle, n_ground = _condense(
        points, sx, sy, azimuth, in_range, height, float(cfg.min_height_m), float(cfg.max_height_m),
        float(cfg.ground_tolerance_m), n_bins, bin_rad, grid_cfg.resolution_m, grid_cfg.no_return_clear_m)
    angles = (np.arange(n_bins) + 0.5) * bin_rad - math.pi
    return ProjectedScan(sensor[:2].copy(), angles, free, obstacles_xy, n_ground, n_obstacle,
                         int(points.shape[0]) - n_obstacle - n_ground)
