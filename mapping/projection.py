"""3D scans to 2D observations: the obstacle band above a locally estimated ground.

`estimate_ground` fits a coarse, robust height field to one scan (see `ProjectionConfig`);
`project_scan` classifies every point by its height above that ground and condenses the scan
into a virtual planar scan for free-space ray casting (one beam per azimuth bin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from mapping.config import GridConfig, ProjectionConfig
from mapping.errors import MappingError


@dataclass(frozen=True)
class GroundSurface:
    """Ground heights (h, w) on a coarse grid of `cell_m` whose cell (0, 0) starts at `origin_xy`."""

    heights_m: np.ndarray
    origin_xy: tuple[float, float]
    cell_m: float

    def height_at(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) metres -> (N,) ground height, bilinear between cell centres."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        u = (xy[:, 0] - self.origin_xy[0]) / self.cell_m - 0.5
        v = (xy[:, 1] - self.origin_xy[1]) / self.cell_m - 0.5
        return ndimage.map_coordinates(self.heights_m, [v, u], order=1, mode="nearest")


@dataclass(frozen=True)
class ProjectedScan:
    """One scan in 2D. angles_rad, free_ranges_m : (B,) virtual beams; obstacles_xy : (M, 2);
    counts of the points by class."""

    sensor_xy: np.ndarray
    angles_rad: np.ndarray
    free_ranges_m: np.ndarray
    obstacles_xy: np.ndarray
    n_ground: int
    n_obstacle: int
    n_other: int


def _cell_percentile(ix: np.ndarray, iy: np.ndarray, z: np.ndarray, shape, percentile: float, min_points: int):
    """Per coarse cell, the `percentile` of z (NaN where fewer than `min_points`). -> (h, w)."""
    flat = iy * shape[1] + ix
    order = np.lexsort((z, flat))
    flat_sorted, z_sorted = flat[order], z[order]
    counts = np.bincount(flat_sorted, minlength=shape[0] * shape[1])
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    enough = counts >= min_points
    pick = starts[enough] + np.floor(percentile / 100.0 * (counts[enough] - 1)).astype(np.int64)
    out = np.full(shape[0] * shape[1], np.nan)
    out[enough] = z_sorted[pick]
    return out.reshape(shape)


def _reject_steep_cells(z_low: np.ndarray, cell_m: float, cfg: ProjectionConfig) -> np.ndarray:
    """Cells that stand more steeply than the allowed slope above the lowest cell within k cells
    (k = 1..window, Chebyshev distance), or sink far below their neighbours' median, are not
    ground. -> (h, w) bool accepted."""
    valid = np.isfinite(z_low)
    high = np.where(valid, z_low, np.inf)
    reject = np.zeros_like(valid)
    for k in range(1, cfg.ground_window_cells + 1):
        lowest = ndimage.minimum_filter(high, size=2 * k + 1, mode="constant", cval=np.inf)
        limit = cfg.max_ground_slope * cell_m * k + cfg.ground_slope_tolerance_m
        reject |= valid & np.isfinite(lowest) & (z_low - lowest > limit)
    # A lone low cell (a return from below the ground) must not veto its neighbours: compare it
    # with the median of its seen 3x3 neighbours (missing ones sort last as +inf).
    padded = np.pad(high, 1, constant_values=np.inf)
    h_, w_ = z_low.shape
    stack = np.sort(np.stack([padded[1 + di:1 + di + h_, 1 + dj:1 + dj + w_]
                              for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]), axis=0)
    count = np.isfinite(stack).sum(axis=0)
    median = np.take_along_axis(stack, np.maximum((count - 1) // 2, 0)[None], axis=0)[0]
    sink_m = 4.0 * cfg.ground_slope_tolerance_m + cfg.max_ground_slope * cell_m
    sunk = valid & (count >= 3) & (z_low < median - sink_m)
    return valid & ~reject & ~sunk


def estimate_ground(points_xyz: np.ndarray, robot_ground_xyz: np.ndarray, cfg: ProjectionConfig) -> GroundSurface:
    """A robust local ground for one scan. points_xyz : (N, 3) world frame; robot_ground_xyz : (3,)
    the ground point under the robot, which anchors the surface where the sensor sees no ground."""
    n = points_xyz.shape[0]
    if n > cfg.ground_sample_points:
        # A golden-ratio sequence: no aliasing with the ring or column order of the points.
        pick = np.floor(np.mod(np.arange(cfg.ground_sample_points) * 0.6180339887498949, 1.0) * n).astype(np.int64)
        sample = points_xyz[pick]
    else:
        sample = points_xyz
    robot = np.asarray(robot_ground_xyz, dtype=np.float64).reshape(3)
    cell = cfg.ground_cell_m
    xy = np.vstack([sample[:, :2], robot[None, :2]])
    x0 = math.floor(xy[:, 0].min() / cell) * cell
    y0 = math.floor(xy[:, 1].min() / cell) * cell
    ix = np.floor((sample[:, 0] - x0) / cell).astype(np.int64)
    iy = np.floor((sample[:, 1] - y0) / cell).astype(np.int64)
    shape = (int(max(iy.max(initial=0), math.floor((robot[1] - y0) / cell))) + 1,
             int(max(ix.max(initial=0), math.floor((robot[0] - x0) / cell))) + 1)
    z_low = _cell_percentile(ix, iy, sample[:, 2], shape, cfg.ground_percentile, cfg.ground_min_points)
    robot_rc = (int((robot[1] - y0) // cell), int((robot[0] - x0) // cell))
    z_low[robot_rc] = robot[2]

    accepted = _reject_steep_cells(z_low, cell, cfg)
    accepted[robot_rc] = True
    # Fill the gaps by normalised convolution of the accepted cells (nearest cell where none is
    # close), keeping accepted cells as measured.
    weight = accepted.astype(np.float64)
    values = np.where(accepted, z_low, 0.0)
    num = ndimage.gaussian_filter(values, 1.5, mode="constant", truncate=3.0)
    den = ndimage.gaussian_filter(weight, 1.5, mode="constant", truncate=3.0)
    _, (near_r, near_c) = ndimage.distance_transform_edt(~accepted, return_indices=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = np.where(den > 1e-3, num / den, z_low[near_r, near_c])
    heights = np.where(accepted, z_low, spread)
    return GroundSurface(heights, (x0, y0), cell)


class BandPoints(NamedTuple):
    """Each point of a scan (N,) classified by its height above the local ground: planar range
    and azimuth from the sensor, in the obstacle band, a ground return."""

    ranges_m: np.ndarray
    azimuth_rad: np.ndarray
    obstacle: np.ndarray
    ground_return: np.ndarray


def classify_band(points_xyz: np.ndarray, sensor_xyz: np.ndarray, robot_ground_xyz: np.ndarray,
                  cfg: ProjectionConfig, max_range_m: float) -> BandPoints:
    """The height band of one scan: finite points (N, 3) in a z-up frame, the sensor origin (3,)
    and the ground under the robot (3,) in the same frame. Points beyond `max_range_m` (planar)
    or closer than `cfg.min_range_m` are neither obstacle nor ground."""
    offsets = points_xyz[:, :2] - sensor_xyz[:2]
    ranges = np.hypot(offsets[:, 0], offsets[:, 1])
    in_range = (ranges >= cfg.min_range_m) & (ranges <= max_range_m)
    ground = estimate_ground(points_xyz[in_range], robot_ground_xyz, cfg)
    height = points_xyz[:, 2] - ground.height_at(points_xyz[:, :2])
    obstacle = in_range & (height >= cfg.min_height_m) & (height <= cfg.max_height_m)
    ground_return = in_range & (height < cfg.ground_tolerance_m)
    return BandPoints(ranges, np.arctan2(offsets[:, 1], offsets[:, 0]), obstacle, ground_return)


def project_scan(points_xyz: np.ndarray, sensor_xyz: np.ndarray, robot_ground_xyz: np.ndarray,
                 cfg: ProjectionConfig, grid_cfg: GridConfig) -> ProjectedScan:
    """Classify one deskewed scan (N, 3) in the world frame and condense it for the grid.

    sensor_xyz : (3,) the LiDAR origin; robot_ground_xyz : (3,) the ground under the robot.
    """
    points = np.asarray(points_xyz, dtype=np.float64).reshape(-1, 3)
    points = points[np.isfinite(points).all(axis=1)]
    if points.shape[0] == 0:
        raise MappingError("empty scan: no finite points to project")
    sensor = np.asarray(sensor_xyz, dtype=np.float64).reshape(3)
    band = classify_band(points, sensor, robot_ground_xyz, cfg, grid_cfg.max_range_m)
    ranges, obstacle, ground_return = band.ranges_m, band.obstacle, band.ground_return

    # One virtual beam per azimuth bin: the nearest obstacle, else the farthest ground return,
    # else (no point at all in the bin) a no-return beam.
    n_bins = int(math.ceil(360.0 / cfg.azimuth_bin_deg))
    bin_rad = 2.0 * math.pi / n_bins
    bins = np.minimum(((band.azimuth_rad + math.pi) / bin_rad).astype(np.int64), n_bins - 1)
    nearest = np.full(n_bins, np.inf)
    np.minimum.at(nearest, bins[obstacle], ranges[obstacle])
    farthest = np.zeros(n_bins)
    np.maximum.at(farthest, bins[ground_return], ranges[ground_return])
    any_point = np.bincount(bins, minlength=n_bins) > 0
    free = np.where(np.isfinite(nearest), nearest - grid_cfg.resolution_m,
                    np.where(farthest > 0, farthest, np.where(any_point, 0.0, grid_cfg.no_return_clear_m)))
    angles = (np.arange(n_bins) + 0.5) * bin_rad - math.pi
    n_obstacle, n_ground = int(obstacle.sum()), int(ground_return.sum())
    return ProjectedScan(sensor[:2].copy(), angles, free, points[obstacle, :2], n_ground, n_obstacle,
                         int(points.shape[0]) - n_obstacle - n_ground)
