"""The compiled kernels of `mapping.projection` give the numbers of the numpy/scipy code they
replaced, to the bit, on real simulated sweeps (orchard rows, 16-beam LiDAR, deskewed into
base_link): the per-cell percentile, the steep/sunk cell test, the gap filling's Gaussian
smoothing and nearest accepted cell (scipy's gaussian_filter and distance_transform_edt, also on
random grids, ties included), the bilinear ground lookup and so the whole height band of
`classify_band`.

The reference functions below are that earlier code, kept here as the specification.
"""

import math

import numpy as np
import pytest
from scipy import ndimage

from mapping import gap_fill, projection
from mapping.config import ProjectionConfig

SWEEPS = 8
RANGE_MAX_M = 25.0


def reference_cell_percentile(ix, iy, z, shape, percentile, min_points):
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


def reference_reject_steep_cells(z_low, cell_m, cfg):
    valid = np.isfinite(z_low)
    high = np.where(valid, z_low, np.inf)
    reject = np.zeros_like(valid)
    for k in range(1, cfg.ground_window_cells + 1):
        lowest = ndimage.minimum_filter(high, size=2 * k + 1, mode="constant", cval=np.inf)
        limit = cfg.max_ground_slope * cell_m * k + cfg.ground_slope_tolerance_m
        reject |= valid & np.isfinite(lowest) & (z_low - lowest > limit)
    padded = np.pad(high, 1, constant_values=np.inf)
    h_, w_ = z_low.shape
    stack = np.sort(np.stack([padded[1 + di:1 + di + h_, 1 + dj:1 + dj + w_]
                              for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]), axis=0)
    count = np.isfinite(stack).sum(axis=0)
    median = np.take_along_axis(stack, np.maximum((count - 1) // 2, 0)[None], axis=0)[0]
    sink_m = 4.0 * cfg.ground_slope_tolerance_m + cfg.max_ground_slope * cell_m
    sunk = valid & (count >= 3) & (z_low < median - sink_m)
    return valid & ~reject & ~sunk


def reference_reject_raised_islands(z_low, accepted, cell_m, cfg):
    if cfg.ground_island_window_cells <= cfg.ground_window_cells:
        return accepted
    high = np.where(accepted, z_low, np.inf)
    kept = accepted.copy()
    for k in range(1, cfg.ground_island_window_cells + 1):
        lowest = ndimage.minimum_filter(high, size=2 * k + 1, mode="constant", cval=np.inf)
        kept &= ~(z_low - lowest > cfg.max_ground_slope * cell_m * k + cfg.ground_slope_tolerance_m)
    return kept


def reference_height_at(surface, xy):
    u = (xy[:, 0] - surface.origin_xy[0]) / surface.cell_m - 0.5
    v = (xy[:, 1] - surface.origin_xy[1]) / surface.cell_m - 0.5
    return ndimage.map_coordinates(surface.heights_m, [v, u], order=1, mode="nearest")


def reference_estimate_ground(points_xyz, robot_ground_xyz, cfg):
    n = points_xyz.shape[0]
    if n > cfg.ground_sample_points:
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
    z_low = reference_cell_percentile(ix, iy, sample[:, 2], shape, cfg.ground_percentile, cfg.ground_min_points)
    robot_rc = (int((robot[1] - y0) // cell), int((robot[0] - x0) // cell))
    z_low[robot_rc] = robot[2]
    accepted = reference_reject_steep_cells(z_low, cell, cfg)
    accepted[robot_rc] = True
    accepted = reference_reject_raised_islands(z_low, accepted, cell, cfg)
    accepted[robot_rc] = True
    weight = accepted.astype(np.float64)
    values = np.where(accepted, z_low, 0.0)
    num = ndimage.gaussian_filter(values, 1.5, mode="constant", truncate=3.0)
    den = ndimage.gaussian_filter(weight, 1.5, mode="constant", truncate=3.0)
    _, (near_r, near_c) = ndimage.distance_transform_edt(~accepted, return_indices=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        spread = np.where(den > 1e-3, num / den, z_low[near_r, near_c])
    heights = np.where(accepted, z_low, spread)
    return projection.GroundSurface(heights, (x0, y0), cell)


def reference_classify_band(points_xyz, sensor_xyz, robot_ground_xyz, cfg, max_range_m):
    offsets = points_xyz[:, :2] - sensor_xyz[:2]
    ranges = np.hypot(offsets[:, 0], offsets[:, 1])
    in_range = (ranges >= cfg.min_range_m) & (ranges <= max_range_m)
    ground = reference_estimate_ground(points_xyz[in_range], robot_ground_xyz, cfg)
    height = points_xyz[:, 2] - reference_height_at(ground, points_xyz[:, :2])
    obstacle = in_range & (height >= cfg.min_height_m) & (height <= cfg.max_height_m)
    ground_return = in_range & (height < cfg.ground_tolerance_m)
    return ranges, np.arctan2(offsets[:, 1], offsets[:, 0]), obstacle, ground_return


@pytest.fixture(scope="module")
def sweeps():
    """SWEEPS deskewed sweeps (N, 3) in base_link, spread over a 20 s orchard run, and the LiDAR origin."""
    from datasets.bags import BagReader
    from datasets.sim import cached_run
    from slam.config import LocalizeConfig
    from slam.extrinsics import resolve
    from slam.localize_inputs import deskewed_base_points, open_recording, sweep_mid_ns

    folder = cached_run("orchard-rows", 20.0, 0)
    cfg = LocalizeConfig()
    recording = open_recording(folder / "bag", "wheel", config=cfg)
    out = []
    with BagReader(folder / "bag") as reader:
        topic = reader.find_topic("lidar", None)
        tf = reader.static_transforms()
        records = [r for _, r in reader.records([topic])]
    for record in records[5::max(1, (len(records) - 5) // SWEEPS)][:SWEEPS]:
        ext = resolve("lidar", record.frame, cfg.base_frame, None, cfg.T_base_lidar, tf, cfg.urdf)
        points = deskewed_base_points(record, recording.odometry, ext.T_base_sensor, sweep_mid_ns(record))
        out.append((points[np.isfinite(points).all(axis=1)], ext.T_base_sensor[:3, 3].copy()))
    assert len(out) == SWEEPS and all(len(p) > 5000 for p, _ in out)
    return out


def test_the_ground_surface_equals_the_numpy_reference_to_the_bit(sweeps):
    cfg = ProjectionConfig()
    for points, _ in sweeps:
        under = np.array([0.0, 0.0, -cfg.base_height_m])
        fast = projection.estimate_ground(points, under, cfg)
        slow = reference_estimate_ground(points, under, cfg)
        assert fast.origin_xy == slow.origin_xy
        np.testing.assert_array_equal(fast.heights_m, slow.heights_m)
        # Inside the surface and beyond its edges (the nearest-edge extension).
        for xy in (points[:, :2], 1.7 * points[:, :2]):
            np.testing.assert_array_equal(fast.height_at(xy), reference_height_at(fast, xy))


def test_the_height_band_equals_the_numpy_reference_to_the_bit(sweeps):
    cfg = ProjectionConfig()
    obstacles = 0
    for points, sensor in sweeps:
        under = np.array([0.0, 0.0, -cfg.base_height_m])
        band = projection.classify_band(points, sensor, under, cfg, RANGE_MAX_M)
        ranges, azimuth, obstacle, ground_return = reference_classify_band(points, sensor, under, cfg, RANGE_MAX_M)
        np.testing.assert_array_equal(band.ranges_m, ranges)
        np.testing.assert_array_equal(band.azimuth_rad, azimuth)
        np.testing.assert_array_equal(band.obstacle, obstacle)
        np.testing.assert_array_equal(band.ground_return, ground_return)
        obstacles += int(obstacle.sum())
    assert obstacles > 1000  # the sweeps see the trees: the comparison is not of empty bands


def test_a_lone_sunk_cell_and_a_steep_cell_are_judged_as_the_reference_judges_them():
    cfg = ProjectionConfig()
    rng = np.random.default_rng(3)
    z = rng.normal(0.0, 0.03, (12, 15))
    z[rng.random(z.shape) < 0.2] = np.nan
    z[4, 5] = -1.0          # a return from below the ground
    z[8, 9] = 0.9           # a step up: a wall, not ground
    fast = projection._reject_steep_cells(z, 0.5, cfg)
    np.testing.assert_array_equal(fast, reference_reject_steep_cells(z, 0.5, cfg))
    assert not fast[4, 5] and not fast[8, 9] and fast.sum() > 50


def test_the_slice_keeps_the_nearest_band_point_per_bin_as_minimum_at_does_with_bad_points_dropped(sweeps):
    from mapping.scan_slice import slice_sweep

    cfg = ProjectionConfig()
    for points, sensor in sweeps[:3]:
        broken = points.copy()
        broken[::97, 1] = np.nan                 # a driver's invalid returns
        broken[::101, 2] = np.inf
        T_base_lidar = np.eye(4)
        T_base_lidar[:3, 3] = sensor
        sliced = slice_sweep(broken, T_base_lidar, 0, cfg, 1.0, RANGE_MAX_M)
        good = broken[np.isfinite(broken).all(axis=1)]
        band = projection.classify_band(good, sensor, np.array([0.0, 0.0, -cfg.base_height_m]), cfg, RANGE_MAX_M)
        bins = np.minimum(((band.azimuth_rad[band.obstacle] + np.pi) / np.radians(1.0)).astype(np.int64), 359)
        nearest = np.full(360, np.inf)
        np.minimum.at(nearest, bins, band.ranges_m[band.obstacle])
        np.testing.assert_array_equal(sliced.scan.ranges_m, nearest)
        assert sliced.band_points == int(band.obstacle.sum()) > 100


def test_the_gap_filling_smooths_and_finds_the_nearest_cell_as_scipy_does_on_random_grids():
    rng = np.random.default_rng(11)
    for _ in range(400):
        shape = tuple(rng.integers(1, 50, 2))
        accepted = rng.random(shape) < rng.choice([0.003, 0.02, 0.1, 0.5])
        accepted[rng.integers(shape[0]), rng.integers(shape[1])] = True
        values = np.where(accepted, rng.normal(0.0, 0.5, shape), 0.0)
        np.testing.assert_array_equal(gap_fill.smooth(values, gap_fill.SMOOTH_WEIGHTS),
                                      ndimage.gaussian_filter(values, 1.5, mode="constant", truncate=3.0))
        _, (near_r, near_c) = ndimage.distance_transform_edt(~accepted, return_indices=True)
        got_r, got_c = gap_fill.nearest_feature(accepted)
        np.testing.assert_array_equal(got_r, near_r)
        np.testing.assert_array_equal(got_c, near_c)
