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
from numba import njit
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
        xy = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        return _bilinear_nearest(np.ascontiguousarray(self.heights_m, dtype=np.float64),
                                 float(self.origin_xy[0]), float(self.origin_xy[1]), float(self.cell_m), xy)


@njit(cache=True)
def _bilinear_nearest(heights, x0, y0, cell_m, xy):
    """scipy's map_coordinates(order=1, mode="nearest") at cell-centre coordinates, term by term
    in its order (the same numbers to the bit), without its per-call overhead."""
    h, w = heights.shape
    out = np.empty(xy.shape[0])
    for i in range(xy.shape[0]):
        u = (xy[i, 0] - x0) / cell_m - 0.5
        v = (xy[i, 1] - y0) / cell_m - 0.5
        r0, c0 = int(np.floor(v)), int(np.floor(u))
        tr, tc = v - r0, u - c0
        wr, wc = (1.0 - tr, tr), (1.0 - tc, tc)
        total = 0.0
        for a in range(2):
            rr = min(max(r0 + a, 0), h - 1)
            for b in range(2):
                total += heights[rr, min(max(c0 + b, 0), w - 1)] * wr[a] * wc[b]
        out[i] = total
    return out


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


@njit(cache=True)
def _select(values, k):
    """The k-th smallest of `values` (1-D, reordered in place): Hoare's selection, linear on average."""
    lo, hi = 0, values.shape[0] - 1
    while lo < hi:
        pivot = values[(lo + hi) // 2]
        i, j = lo, hi
        while i <= j:
            while values[i] < pivot:
                i += 1
            while values[j] > pivot:
                j -= 1
            if i <= j:
                values[i], values[j] = values[j], values[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            break
    return values[k]


@njit(cache=True)
def _cell_percentile(ix, iy, z, shape, percentile, min_points):
    """Per coarse cell, the `percentile` of z (NaN where fewer than `min_points`). -> (h, w).
    A counting sort by cell, then a selection within each cell (no sort of all points)."""
    h, w = shape
    flat = iy * w + ix
    counts = np.zeros(h * w, np.int64)
    for f in flat:
        counts[f] += 1
    starts = np.zeros(h * w + 1, np.int64)
    for c in range(h * w):
        starts[c + 1] = starts[c] + counts[c]
    fill = starts[:-1].copy()
    z_by_cell = np.empty(len(z))
    for i in range(len(z)):
        z_by_cell[fill[flat[i]]] = z[i]
        fill[flat[i]] += 1
    out = np.full(h * w, np.nan)
    for c in range(h * w):
        if counts[c] >= min_points and counts[c] > 0:
            k = int(np.floor(percentile / 100.0 * (counts[c] - 1)))
            out[c] = _select(z_by_cell[starts[c]:starts[c + 1]], k)
    return out.reshape(h, w)


@njit(cache=True)
def _reject_steep_cells_kernel(z_low, cell_m, max_slope, tolerance_m, window):
    h, w = z_low.shape
    accepted = np.zeros((h, w), np.bool_)
    sink_m = 4.0 * tolerance_m + max_slope * cell_m
    ring = np.empty(8)
    for r in range(h):
        for c in range(w):
            z = z_low[r, c]
            if not np.isfinite(z):
                continue
            # Steep: above some cell at Chebyshev distance d by more than the slope allows at d.
            steep = False
            for dr in range(-window, window + 1):
                rr = r + dr
                if rr < 0 or rr >= h:
                    continue
                for dc in range(-window, window + 1):
                    cc = c + dc
                    if cc < 0 or cc >= w or (dr == 0 and dc == 0):
                        continue
                    zn = z_low[rr, cc]
                    if np.isfinite(zn) and z - zn > max_slope * cell_m * max(abs(dr), abs(dc)) + tolerance_m:
                        steep = True
                        break
                if steep:
                    break
            if steep:
                continue
            # Sunk: far below the median of its seen 3x3 neighbours.
            n = 0
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    rr, cc = r + dr, c + dc
                    if (dr or dc) and 0 <= rr < h and 0 <= cc < w and np.isfinite(z_low[rr, cc]):
                        ring[n] = z_low[rr, cc]
                        n += 1
            if n >= 3 and z < _select(ring[:n], (n - 1) // 2) - sink_m:
                continue
            accepted[r, c] = True
    return accepted


def _reject_steep_cells(z_low: np.ndarray, cell_m: float, cfg: ProjectionConfig) -> np.ndarray:
    """Cells that stand more steeply than the allowed slope above the lowest cell within k cells
    (k = 1..window, Chebyshev distance), or sink far below their neighbours' median, are not
    ground. -> (h, w) bool accepted. A lone low cell (a return from below the ground) must not
    veto its neighbours: it is compared with the median of its seen 3x3 neighbours."""
    return _reject_steep_cells_kernel(np.ascontiguousarray(z_low, dtype=np.float64), float(cell_m),
                                      float(cfg.max_ground_slope), float(cfg.ground_slope_tolerance_m),
                                      int(cfg.ground_window_cells))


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
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = num / den
    far = ~accepted & ~(den > 1e-3)
    if far.any():  # the nearest accepted cell, only where the smoothing reaches none
        _, (near_r, near_c) = ndimage.distance_transform_edt(~accepted, return_indices=True)
        spread[far] = z_low[near_r[far], near_c[far]]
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
    near = points_xyz[in_range]
    ground = estimate_ground(near, robot_ground_xyz, cfg)
    height = near[:, 2] - ground.height_at(near[:, :2])
    obstacle, ground_return = np.zeros_like(in_range), np.zeros_like(in_range)
    obstacle[in_range] = (height >= cfg.min_height_m) & (height <= cfg.max_height_m)
    ground_return[in_range] = height < cfg.ground_tolerance_m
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
