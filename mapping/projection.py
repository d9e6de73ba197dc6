"""3D scans to 2D observations: the obstacle band above a locally estimated ground.

`estimate_ground` fits a coarse, robust height field to one scan (see `ProjectionConfig`);
`project_scan` classifies every point by its height above that ground and condenses the scan
into a virtual planar scan for free-space ray casting (one beam per azimuth bin).

The compiled kernels give the numbers of the numpy/scipy code they replaced to the bit (that code
is kept in tests/test_projection_kernels.py as the specification): the same operations in the
same order, without the temporaries and per-call overheads of many small array passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from mapping.config import GridConfig, ProjectionConfig
from mapping.errors import MappingError
from mapping.gap_fill import fill_gaps, nearest_feature_in_rows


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


@njit(cache=True, nogil=True)
def _bilinear(heights, x0, y0, cell_m, x, y):
    """scipy's map_coordinates(order=1, mode="nearest") at the cell-centre coordinates of (x, y),
    term by term in its order (the same number to the bit)."""
    h, w = heights.shape
    u = (x - x0) / cell_m - 0.5
    v = (y - y0) / cell_m - 0.5
    r0, c0 = int(np.floor(v)), int(np.floor(u))
    tr, tc = v - r0, u - c0
    wr, wc = (1.0 - tr, tr), (1.0 - tc, tc)
    total = 0.0
    for a in range(2):
        rr = min(max(r0 + a, 0), h - 1)
        for b in range(2):
            total += heights[rr, min(max(c0 + b, 0), w - 1)] * wr[a] * wc[b]
    return total


@njit(cache=True, nogil=True)
def _bilinear_nearest(heights, x0, y0, cell_m, xy):
    """(N, 2) -> (N,) `_bilinear` at each point."""
    out = np.empty(xy.shape[0])
    for i in range(xy.shape[0]):
        out[i] = _bilinear(heights, x0, y0, cell_m, xy[i, 0], xy[i, 1])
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


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def _or_inf(z):
    """An unseen cell (NaN) as infinitely high: never the lowest."""
    return z if z == z else np.inf


@njit(cache=True, nogil=True)
def _reject_steep_cells_kernel(z_low, cell_m, max_slope, tolerance_m, window):
    h, w = z_low.shape
    accepted = np.zeros((h, w), np.bool_)
    sink_m = 4.0 * tolerance_m + max_slope * cell_m
    limit = np.empty(window + 1)   # the rise allowed at Chebyshev distance d
    for d in range(window + 1):
        limit[d] = max_slope * cell_m * d + tolerance_m
    # NaN around the edges: an unseen or missing neighbour compares False.
    padded = np.full((h + 2 * window, w + 2 * window), np.nan)
    padded[window:window + h, window:window + w] = z_low
    ring = np.empty(8)
    for r in range(h):
        for c in range(w):
            z = z_low[r, c]
            if not np.isfinite(z):
                continue
            # Steep: above some cell at Chebyshev distance d by more than the slope allows at d,
            # that is (the allowance grows with d, z - x falls as x grows) above the lowest cell
            # within distance d by more than the allowance at d.
            lowest = np.inf
            steep = False
            pr, pc = r + window, c + window
            for d in range(1, window + 1):
                for dc in range(-d, d + 1):   # the ring's top and bottom rows ...
                    lowest = min(lowest, _or_inf(padded[pr - d, pc + dc]), _or_inf(padded[pr + d, pc + dc]))
                for dr in range(-d + 1, d):   # ... and its sides
                    lowest = min(lowest, _or_inf(padded[pr + dr, pc - d]), _or_inf(padded[pr + dr, pc + d]))
                if z - lowest > limit[d]:
                    steep = True
                    break
            if steep:
                continue
            # Sunk: far below the median of its seen 3x3 neighbours.
            n = 0
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    zn = padded[r + window + dr, c + window + dc]
                    if (dr or dc) and np.isfinite(zn):
                        ring[n] = zn
                        n += 1
            if n >= 3 and z < _select(ring[:n], (n - 1) // 2) - sink_m:
                continue
            accepted[r, c] = True
    return accepted


@njit(cache=True, nogil=True)
def _islands_kernel(z_low, accepted, cell_m, max_slope, tolerance_m, window):
    h, w = z_low.shape
    kept = accepted.copy()
    # lowest[r, c]: the lowest accepted cell within Chebyshev distance d, grown one ring per d
    # (a 3 x 3 minimum of the previous one, by rows then by columns)
    lowest = np.where(accepted, z_low, np.inf)
    rows = np.empty((h, w))
    for d in range(1, window + 1):
        for r in range(h):
            for c in range(w):
                rows[r, c] = min(lowest[r, max(c - 1, 0)], lowest[r, c], lowest[r, min(c + 1, w - 1)])
        for r in range(h):
            for c in range(w):
                lowest[r, c] = min(rows[max(r - 1, 0), c], rows[r, c], rows[min(r + 1, h - 1), c])
        limit = max_slope * cell_m * d + tolerance_m
        for r in range(h):
            for c in range(w):
                if kept[r, c] and z_low[r, c] - lowest[r, c] > limit:
                    kept[r, c] = False
    return kept


def reject_raised_islands(z_low: np.ndarray, accepted: np.ndarray, cell_m: float, cfg: ProjectionConfig) -> np.ndarray:
    """The accepted cells (h, w) bool less those that stand more steeply than the allowed slope
    above an accepted cell up to `ground_island_window_cells` away. A LiDAR high on a mast sees a
    canopy from above and the ground under and beside it not at all (hidden by the canopy): the
    canopy's top has no seen cell below it within the steep test's window and passes for ground,
    which puts the canopy itself in the band. Only accepted cells are compared, so that a lone
    return from below the ground (a sunk cell, rejected) vetoes nothing this far."""
    if cfg.ground_island_window_cells <= cfg.ground_window_cells:
        return accepted
    return _islands_kernel(np.ascontiguousarray(z_low, dtype=np.float64), np.ascontiguousarray(accepted),
                           float(cell_m), float(cfg.max_ground_slope), float(cfg.ground_slope_tolerance_m),
                           int(cfg.ground_island_window_cells))


def _reject_steep_cells(z_low: np.ndarray, cell_m: float, cfg: ProjectionConfig) -> np.ndarray:
    """Cells that stand more steeply than the allowed slope above the lowest cell within k cells
    (k = 1..window, Chebyshev distance), or sink far below their neighbours' median, are not
    ground. -> (h, w) bool accepted. A lone low cell (a return from below the ground) must not
    veto its neighbours: it is compared with the median of its seen 3x3 neighbours."""
    return _reject_steep_cells_kernel(np.ascontiguousarray(z_low, dtype=np.float64), float(cell_m),
                                      float(cfg.max_ground_slope), float(cfg.ground_slope_tolerance_m),
                                      int(cfg.ground_window_cells))


@njit(cache=True, nogil=True)
def _ground_sample(points, index, max_points):
    """The rows `index` of points (N, 3), at most `max_points` of them picked by a golden-ratio
    sequence (no aliasing with the ring or column order of the points). -> (S, 3)."""
    n = index.shape[0]
    thin = n > max_points
    out = np.empty((max_points if thin else n, 3))
    for k in range(out.shape[0]):
        i = index[int(np.floor((k * 0.6180339887498949) % 1.0 * n))] if thin else index[k]
        out[k, 0], out[k, 1], out[k, 2] = points[i, 0], points[i, 1], points[i, 2]
    return out


@njit(cache=True, nogil=True)
def _cells_of(sample, x0, y0, cell_m):
    """(S, 3) -> the coarse cell (ix, iy) of each point, (S,) each."""
    ix, iy = np.empty(sample.shape[0], np.int64), np.empty(sample.shape[0], np.int64)
    for k in range(sample.shape[0]):
        ix[k] = int(np.floor((sample[k, 0] - x0) / cell_m))
        iy[k] = int(np.floor((sample[k, 1] - y0) / cell_m))
    return ix, iy


def estimate_ground(points_xyz: np.ndarray, robot_ground_xyz: np.ndarray, cfg: ProjectionConfig) -> GroundSurface:
    """A robust local ground for one scan. points_xyz : (N, 3) world frame; robot_ground_xyz : (3,)
    the ground point under the robot, which anchors the surface where the sensor sees no ground."""
    points = np.ascontiguousarray(points_xyz, dtype=np.float64).reshape(-1, 3)
    return _ground_of(points, np.arange(points.shape[0]), robot_ground_xyz, cfg)


@njit(cache=True, nogil=True)
def _cells_read(points, index, shape, x0, y0, cell_m):
    """(h, w) bool: the cells `_bilinear` reads for the points `index` of points (N, 3)."""
    h, w = shape
    read = np.zeros((h, w), np.bool_)
    for k in range(index.shape[0]):
        i = index[k]
        r0 = int(np.floor((points[i, 1] - y0) / cell_m - 0.5))
        c0 = int(np.floor((points[i, 0] - x0) / cell_m - 0.5))
        for a in range(2):
            rr = min(max(r0 + a, 0), h - 1)
            for b in range(2):
                read[rr, min(max(c0 + b, 0), w - 1)] = True
    return read


def _ground_cells(points: np.ndarray, index: np.ndarray, robot_ground_xyz: np.ndarray, cfg: ProjectionConfig):
    """The measured part of `estimate_ground` of the rows `index` of points (N, 3), without
    gathering them all: -> z_low (h, w), accepted (h, w) bool, origin (x0, y0), cell_m."""
    sample = _ground_sample(points, index, cfg.ground_sample_points)
    robot = np.asarray(robot_ground_xyz, dtype=np.float64).reshape(3)
    cell = cfg.ground_cell_m
    x0 = math.floor(np.min(sample[:, 0], initial=robot[0]) / cell) * cell
    y0 = math.floor(np.min(sample[:, 1], initial=robot[1]) / cell) * cell
    ix, iy = _cells_of(sample, x0, y0, cell)
    shape = (int(max(iy.max(initial=0), math.floor((robot[1] - y0) / cell))) + 1,
             int(max(ix.max(initial=0), math.floor((robot[0] - x0) / cell))) + 1)
    z_low = _cell_percentile(ix, iy, sample[:, 2].copy(), shape, cfg.ground_percentile, cfg.ground_min_points)
    robot_rc = (int((robot[1] - y0) // cell), int((robot[0] - x0) // cell))
    z_low[robot_rc] = robot[2]

    accepted = _reject_steep_cells(z_low, cell, cfg)
    accepted[robot_rc] = True
    accepted = reject_raised_islands(z_low, accepted, cell, cfg)
    accepted[robot_rc] = True
    return z_low, accepted, (x0, y0), cell


def _ground_of(points: np.ndarray, index: np.ndarray, robot_ground_xyz: np.ndarray,
               cfg: ProjectionConfig) -> GroundSurface:
    """`estimate_ground` of the rows `index` of points (N, 3), every cell filled."""
    z_low, accepted, origin, cell = _ground_cells(points, index, robot_ground_xyz, cfg)
    return GroundSurface(fill_gaps(z_low, accepted), origin, cell)


@njit(cache=True, nogil=True)
def _fill_far(heights, z_low, accepted, wanted):
    """`fill_gaps`' last step on its result without it (`heights`, NaN where the convolution
    reaches no accepted cell): those cells take their nearest accepted cell's height, in the rows
    where such a cell is `wanted` (h, w). -> heights (h, w), a copy."""
    h, w = heights.shape
    far_rows = np.zeros(h, np.bool_)
    for r in range(h):
        for c in range(w):
            far_rows[r] |= wanted[r, c] and heights[r, c] != heights[r, c]
    out = heights.copy()
    if not far_rows.any():
        return out
    near_r, near_c = nearest_feature_in_rows(accepted, far_rows)
    for r in range(h):
        if far_rows[r]:
            for c in range(w):
                if out[r, c] != out[r, c]:
                    out[r, c] = z_low[near_r[r, c], near_c[r, c]]
    return out


def load_far_fill() -> None:
    """Load (or compile) the kernels the height band calls only for points that read a cell the
    ground's convolution does not reach: start-up work, not the first scan with such a point."""
    heights = np.full((2, 2), np.nan)
    wanted = _cells_read(np.zeros((1, 3)), np.zeros(1, np.int64), heights.shape, 0.0, 0.0, 1.0)
    _fill_far(heights, np.zeros((2, 2)), np.ones((2, 2), np.bool_), wanted)


@njit(cache=True, nogil=True)
def _planar_ranges(points, sx, sy, min_range_m, max_range_m):
    """-> the planar offsets dx, dy (N,) of each point from (sx, sy) and its range (np.hypot's),
    and the indices (M,) of those within [min_range_m, max_range_m]."""
    n = points.shape[0]
    dx, dy, ranges, index = np.empty(n), np.empty(n), np.empty(n), np.empty(n, np.int64)
    m = 0
    for i in range(n):
        dx[i], dy[i] = points[i, 0] - sx, points[i, 1] - sy
        ranges[i] = math.hypot(dx[i], dy[i])
        if ranges[i] >= min_range_m and ranges[i] <= max_range_m:
            index[m] = i
            m += 1
    return dx, dy, ranges, index[:m]


@njit(cache=True, nogil=True)
def _band_classes(n, index, height, min_height_m, max_height_m, ground_tolerance_m):
    """(N,) bool each: the points `index` (M,) whose heights (M,) lie in the obstacle band, and
    those below the ground tolerance."""
    obstacle, ground_return = np.zeros(n, np.bool_), np.zeros(n, np.bool_)
    for k in range(index.shape[0]):
        obstacle[index[k]] = height[k] >= min_height_m and height[k] <= max_height_m
        ground_return[index[k]] = height[k] < ground_tolerance_m
    return obstacle, ground_return


@njit(cache=True, nogil=True)
def _within_range(points, sx, sy, min_range_m, max_range_m):
    """The indices of `_planar_ranges` alone: the squared range decides all points but those
    within round-off of a bound (hypot is within an ulp of the true range), which take hypot."""
    lo_out, lo_in = (min_range_m * (1.0 - 1e-9)) ** 2, (min_range_m * (1.0 + 1e-9)) ** 2
    hi_in, hi_out = (max_range_m * (1.0 - 1e-9)) ** 2, (max_range_m * (1.0 + 1e-9)) ** 2
    index = np.empty(points.shape[0], np.int64)
    m = 0
    for i in range(points.shape[0]):
        dx, dy = points[i, 0] - sx, points[i, 1] - sy
        r_sq = dx * dx + dy * dy
        if r_sq < lo_out or r_sq > hi_out:
            continue
        if r_sq < lo_in or r_sq > hi_in or r_sq < 1e-280:   # near a bound, or the square underflows
            r = math.hypot(dx, dy)
            if not (r >= min_range_m and r <= max_range_m):
                continue
        index[m] = i
        m += 1
    return index[:m]


@njit(cache=True, nogil=True)
def _heights_above(points, index, heights, x0, y0, cell_m):
    """(M,) the height of the points `index` above the ground surface."""
    out = np.empty(index.shape[0])
    for k in range(index.shape[0]):
        i = index[k]
        out[k] = points[i, 2] - _bilinear(heights, x0, y0, cell_m, points[i, 0], points[i, 1])
    return out


def _band_heights(points: np.ndarray, index: np.ndarray, robot_ground_xyz: np.ndarray,
                  cfg: ProjectionConfig) -> np.ndarray:
    """The ground estimated from the points `index` (those in range), and their heights above it (M,).

    The nearest-cell fill of `fill_gaps` is needed only in the rows of cells that the points'
    heights read and the convolution does not reach. Those points are the ones whose height
    comes out NaN from the convolution alone (a few hundred of ~20k): the cells they read are
    found and filled, their heights taken again (every cell read is then `fill_gaps`' to the bit)."""
    z_low, accepted, (x0, y0), cell = _ground_cells(points, index, robot_ground_xyz, cfg)
    near = fill_gaps(z_low, accepted, np.zeros(z_low.shape, np.bool_))
    height = _heights_above(points, index, near, float(x0), float(y0), float(cell))
    far = np.flatnonzero(np.isnan(height))
    if far.size:
        wanted = _cells_read(points, index[far], z_low.shape, x0, y0, cell)
        heights = _fill_far(near, z_low, accepted, wanted)
        height[far] = _heights_above(points, index[far], heights, float(x0), float(y0), float(cell))
    return height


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
    points = np.ascontiguousarray(points_xyz, dtype=np.float64).reshape(-1, 3)
    sx, sy = float(sensor_xyz[0]), float(sensor_xyz[1])
    dx, dy, ranges, in_range = _planar_ranges(points, sx, sy, float(cfg.min_range_m), float(max_range_m))
    height = _band_heights(points, in_range, robot_ground_xyz, cfg)
    obstacle, ground_return = _band_classes(points.shape[0], in_range, height, float(cfg.min_height_m),
                                            float(cfg.max_height_m), float(cfg.ground_tolerance_m))
    # numpy's arctan2 (SIMD where the CPU has it) is not libm's atan2 to the bit: kept. The ranges
    # go out with numpy's own float64: a cached kernel's arrays carry an unpickled copy of it, for
    # which ufunc.at (project_scan) leaves its fast path and runs 20x slower.
    return BandPoints(ranges.view(np.float64), np.arctan2(dy, dx), obstacle, ground_return)


def in_range_heights(points: np.ndarray, sensor_xyz: np.ndarray, robot_ground_xyz: np.ndarray,
                     cfg: ProjectionConfig, max_range_m: float) -> tuple[np.ndarray, np.ndarray]:
    """The height band's measure without classes, ranges or azimuths: the indices (M,) of the
    points (N, 3) within the planar range bounds of `classify_band`, and their heights (M,)
    above the local ground."""
    in_range = _within_range(points, float(sensor_xyz[0]), float(sensor_xyz[1]), float(cfg.min_range_m),
                             float(max_range_m))
    return in_range, _band_heights(points, in_range, robot_ground_xyz, cfg)


def band_obstacles(points_xyz: np.ndarray, sensor_xyz: np.ndarray, robot_ground_xyz: np.ndarray,
                   cfg: ProjectionConfig, max_range_m: float) -> np.ndarray:
    """The indices of the points that `classify_band` puts in the obstacle band, without the
    range and azimuth of every point (a slice needs those of the band only). points (N, 3)."""
    points = np.ascontiguousarray(points_xyz, dtype=np.float64).reshape(-1, 3)
    in_range, height = in_range_heights(points, sensor_xyz, robot_ground_xyz, cfg, max_range_m)
    return in_range[(height >= cfg.min_height_m) & (height <= cfg.max_height_m)]


@njit(cache=True, nogil=True)
def finite_rows(points):
    """(N,) the rows (N, 3) whose coordinates are all finite."""
    out = np.empty(points.shape[0], np.bool_)
    for i in range(points.shape[0]):
        out[i] = np.isfinite(points[i, 0]) and np.isfinite(points[i, 1]) and np.isfinite(points[i, 2])
    return out


def project_scan(points_xyz: np.ndarray, sensor_xyz: np.ndarray, robot_ground_xyz: np.ndarray,
                 cfg: ProjectionConfig, grid_cfg: GridConfig) -> ProjectedScan:
    """Classify one deskewed scan (N, 3) in the world frame and condense it for the grid.

    sensor_xyz : (3,) the LiDAR origin; robot_ground_xyz : (3,) the ground under the robot.
    """
    points = np.ascontiguousarray(points_xyz, dtype=np.float64).reshape(-1, 3)
    finite = finite_rows(points)
    if not finite.all():
        points = points[finite]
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
