"""The compiled grid path gives the cells of the previous implementation, to the bit.

Checked piece by piece (the beams' lines against OpenCV's `polylines`, the condensed virtual
scan against `projection.project_scan`) and whole: the grid pass of a 20 s simulated orchard
bag on two processes against a sequential pass through the reference integration below (the
OpenCV-drawn implementation the compiled one replaced).
"""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from mapping.builder import MapBuilder
from mapping.config import MappingConfig
from mapping.raycast import MISS, draw_beams


class ReferenceGrid:
    """The grid's previous storage, which `reference_integrate` updates: one dense array per field,
    grown by the config's margin where an observation reaches beyond it."""

    def __init__(self, config):
        self.config, self.resolution_m = config, config.resolution_m
        self.log_odds = np.zeros((0, 0), np.float32)
        self.hits, self.misses = np.zeros((0, 0), np.uint16), np.zeros((0, 0), np.uint16)
        self.offset_rc = np.zeros(2, np.int64)
        self.rays_cast = self.hits_inserted = 0

    @property
    def observed(self):
        return (self.hits != 0) | (self.misses != 0)

    def global_cells(self, xy):
        return np.floor(np.asarray(xy, float).reshape(-1, 2)[:, ::-1] / self.resolution_m).astype(np.int64)

    def _ensure(self, lo_rc, hi_rc):
        h, w = self.log_odds.shape
        cur_lo, cur_hi = (self.offset_rc, self.offset_rc + [h - 1, w - 1]) if h else (lo_rc, hi_rc)
        if h and (lo_rc >= cur_lo).all() and (hi_rc <= cur_hi).all():
            return
        margin = max(int(math.ceil(self.config.grow_margin_m / self.resolution_m)), 1)
        new_lo = np.where(lo_rc < cur_lo, lo_rc - margin, cur_lo) if h else lo_rc - margin
        new_hi = np.where(hi_rc > cur_hi, hi_rc + margin, cur_hi) if h else hi_rc + margin
        r0, c0 = (self.offset_rc - new_lo).astype(int) if h else (0, 0)
        for name in ("log_odds", "hits", "misses"):
            grown = np.zeros(tuple(int(v) for v in new_hi - new_lo + 1), getattr(self, name).dtype)
            grown[r0:r0 + h, c0:c0 + w] = getattr(self, name)
            setattr(self, name, grown)
        self.offset_rc = new_lo.astype(np.int64)


def same_cells(grid, reference: ReferenceGrid) -> bool:
    """Whether the tiled `grid` (mapping.grid.LogOddsGrid) holds the cells of `reference`, to the
    bit, and observed none beyond them."""
    log_odds, hits, misses = grid.cells(reference.offset_rc, reference.log_odds.shape)
    return (np.array_equal(log_odds, reference.log_odds) and np.array_equal(hits, reference.hits)
            and np.array_equal(misses, reference.misses) and grid.observed.sum() == reference.observed.sum())


def reference_integrate(grid: ReferenceGrid, sensor_xy, angles_rad, free_ranges_m, hits_xy, miss_log_odds):
    """The previous `LogOddsGrid.integrate` (OpenCV fill and lines, numpy masked updates, dense arrays)."""
    import cv2

    cfg, res, scale, shift = grid.config, grid.resolution_m, 16.0, 4
    sensor_xy = np.asarray(sensor_xy, float).reshape(2)
    angles = np.asarray(angles_rad, float).reshape(-1)
    free = np.clip(np.nan_to_num(np.asarray(free_ranges_m, float), nan=0.0, posinf=0.0), 0.0, cfg.max_free_range_m)
    hits = np.asarray(hits_xy, float).reshape(-1, 2)
    hits = hits[np.isfinite(hits).all(axis=1)]
    keep = free > 0
    angles, free = np.mod(angles[keep] + np.pi, 2.0 * np.pi) - np.pi, free[keep]
    order = np.argsort(angles, kind="stable")
    angles, free = angles[order], free[order]
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    ends = sensor_xy + directions * free[:, None]
    extent = np.vstack([sensor_xy[None], ends, hits])
    lo = grid.global_cells(extent.min(axis=0)[None])[0] - 1
    hi = grid.global_cells(extent.max(axis=0)[None])[0] + 1
    grid._ensure(lo, hi)
    r0, c0 = (lo - grid.offset_rc).astype(int)
    shape = tuple(int(v) for v in hi - lo + 1)
    free_mask = np.zeros(shape, np.uint8)
    origin_px = (lo[::-1] + 0.5) * res

    def to_px(xy):
        return np.round((xy - origin_px) / res * scale).astype(np.int32)

    gaps = np.diff(np.append(angles, angles[0] + 2.0 * np.pi))
    filled = gaps <= math.radians(cfg.max_beam_gap_deg)
    wedge = np.where(filled, np.minimum(free, np.roll(free, -1)), 0.0)
    if angles.size > 1 and filled.any():
        radii = np.column_stack([np.roll(wedge, 1), wedge]).reshape(-1)
        polygon = to_px(sensor_xy + np.repeat(directions, 2, axis=0) * radii[:, None])
        cv2.fillPoly(free_mask, [polygon.reshape(-1, 1, 2)], 1, cv2.LINE_8, shift)
    segments = np.stack([np.broadcast_to(to_px(sensor_xy[None]), (ends.shape[0], 2)), to_px(ends)], axis=1)
    cv2.polylines(free_mask, list(segments.reshape(-1, 2, 1, 2)), False, 1, 1, cv2.LINE_8, shift)
    hit_mask = np.zeros(shape, bool)
    rc = grid.global_cells(hits) - lo
    hit_mask[rc[:, 0], rc[:, 1]] = True
    free_mask[hit_mask] = 0
    rows, cols = slice(r0, r0 + shape[0]), slice(c0, c0 + shape[1])
    window, seen = grid.log_odds[rows, cols], grid.observed[rows, cols]
    missed = free_mask.view(bool)
    for mask, step in ((missed, miss_log_odds), (hit_mask, cfg.hit_log_odds)):
        np.add(window, np.float32(step), out=window, where=mask)
        np.logical_or(seen, mask, out=seen)
    np.clip(window, cfg.min_log_odds, cfg.max_log_odds, out=window)
    grid.hits[rows, cols] += hit_mask
    grid.misses[rows, cols] += missed
    grid.rays_cast += int(angles.size)
    grid.hits_inserted += int(hits.shape[0])


def test_the_beams_are_the_pixels_of_opencv_polylines():
    import cv2

    rng = np.random.default_rng(0)
    for trial in range(60):
        h, w = (int(v) for v in rng.integers(5, 300, 2))
        origin = np.array([rng.integers(0, (w - 1) * 16 + 8), rng.integers(0, (h - 1) * 16 + 8)], np.int32)
        ends = np.column_stack([rng.integers(0, (w - 1) * 16 + 8, 300), rng.integers(0, (h - 1) * 16 + 8, 300)])
        ends = ends.astype(np.int32)
        ends[:40, 1], ends[40:80, 0] = origin[1], origin[0]  # level and plumb lines too
        expected, drawn = np.zeros((h, w), np.uint8), np.zeros((h, w), np.uint8)
        segments = np.stack([np.broadcast_to(origin, ends.shape), ends], axis=1)
        cv2.polylines(expected, list(segments.reshape(-1, 2, 1, 2)), False, MISS, 1, cv2.LINE_8, 4)
        draw_beams(drawn, origin, ends, 4, MISS)
        np.testing.assert_array_equal(drawn, expected)


@pytest.fixture(scope="module")
def sim_bag():
    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum
    from slam.config import OdometryConfig
    from slam.lidar_grid import lidar_extrinsics

    run = cached_run("orchard-rows", 20.0, 0)
    T_base_lidar, _ = lidar_extrinsics(run / "bag", "/points", "base_link", OdometryConfig())
    return run / "bag", read_tum(run / "ground_truth.tum"), T_base_lidar


def test_the_compiled_virtual_scan_is_project_scan_to_the_bit(sim_bag):
    from datasets.bags import BagReader
    from mapping.beams import project_scan_fast
    from mapping.projection import project_scan
    from slam.map_pipeline import deskewed_points

    bag, trajectory, T_base_lidar = sim_bag
    cfg = MappingConfig()
    with BagReader(bag) as reader:
        for k, (_, scan) in enumerate(reader.records(["/points"])):
            if k % 40:
                continue
            points, T_world_lidar, T_world_base = deskewed_points(scan, trajectory, T_base_lidar)
            points[::97] = np.nan  # non-finite points are dropped by both
            args = (points, T_world_lidar[:3, 3], T_world_base[:3, 3], cfg.projection, cfg.grid)
            expected, got = project_scan(*args), project_scan_fast(*args)
            for name in ("sensor_xy", "angles_rad", "free_ranges_m", "obstacles_xy", "n_ground", "n_obstacle",
                         "n_other"):
                np.testing.assert_array_equal(getattr(got, name), getattr(expected, name), err_msg=name)


def test_the_two_process_grid_pass_builds_the_cells_of_the_reference_implementation(sim_bag):
    from datasets.bags import BagReader
    from mapping.projection import project_scan
    from slam.lidar_grid import grid_pass

    bag, trajectory, T_base_lidar = sim_bag
    cfg = MappingConfig()
    builder = MapBuilder(cfg, trajectory.frame)
    done = grid_pass(bag, "/points", trajectory, T_base_lidar, builder, 0.5, keep_points=True, workers=2)
    assert done.workers == 2 and done.main_cpu_s > 0 and done.worker_cpu_s > 0

    # the reference: one process, einsum deskew, project_scan, the OpenCV-drawn integration
    from slam.deskew import poses_at_ns
    from slam.map_pipeline import GRID_BUCKETS

    reference = ReferenceGrid(cfg.grid)
    stamps = []
    with BagReader(bag) as reader:
        for _, scan in reader.records(["/points"]):
            t = scan.point_stamps_ns
            lo, hi = int(t.min()), int(t.max())
            knots = np.linspace(lo, hi, GRID_BUCKETS).astype(np.int64)
            T_world_base = poses_at_ns(trajectory.stamps_ns, trajectory.poses, np.append(knots, scan.stamp_ns))
            T_world_lidar = T_world_base @ T_base_lidar
            last = GRID_BUCKETS - 1
            which = np.minimum(np.round((t - lo) / (hi - lo) * last).astype(np.int64), last)
            points = np.einsum("nij,nj->ni", T_world_lidar[which, :3, :3], scan.points) + T_world_lidar[which, :3, 3]
            p = project_scan(points, T_world_lidar[-1, :3, 3], T_world_base[-1, :3, 3], cfg.projection, cfg.grid)
            reference_integrate(reference, p.sensor_xy, p.angles_rad, p.free_ranges_m, p.obstacles_xy,
                                cfg.projection.miss_log_odds)
            stamps.append(scan.stamp_ns)
    grid = builder.log_odds
    assert [r.stamp_ns for r in done.scans] == stamps and builder.scans == len(stamps) == 200
    assert same_cells(grid, reference)
    assert grid.rays_cast == reference.rays_cast and grid.hits_inserted == reference.hits_inserted
    exported = builder.log_odds.to_occupancy_grid(min_hit_share=1.0)
    first = grid.global_cells(np.array(exported.origin_xy) + grid.resolution_m / 2)[0] - reference.offset_rc
    window = tuple(slice(a, a + n) for a, n in zip(first, exported.shape))
    occ = cfg.grid.occupied_probability
    occupied = reference.observed[window] & (reference.log_odds[window] > math.log(occ / (1 - occ)))
    assert occupied.sum() > 1000 and np.array_equal(exported.data == 100, occupied)
    assert all(r.sample_xyz.shape[1] == 3 and len(r.sample_xyz) >= 1000 for r in done.scans)


def test_an_error_in_the_worker_process_reaches_the_caller(sim_bag, monkeypatch):
    import os

    import slam.lidar_grid as lidar_grid
    from datasets.errors import DatasetError

    bag, trajectory, T_base_lidar = sim_bag
    parent, real = os.getpid(), lidar_grid._observe_chunk

    def fails_in_the_worker(job, reader, start_s, end_s):
        if os.getpid() != parent:
            raise DatasetError("bag: cannot read message 7 (truncated)")
        return real(job, reader, start_s, end_s)

    monkeypatch.setattr(lidar_grid, "_observe_chunk", fails_in_the_worker)
    with pytest.raises(DatasetError, match=r"^bag: cannot read message 7 \(truncated\)$"):
        lidar_grid.grid_pass(bag, "/points", trajectory, T_base_lidar, MapBuilder(), 0.5, False, workers=2)


def test_a_worker_process_that_dies_is_reported_not_waited_for(sim_bag, monkeypatch):
    import os

    import slam.lidar_grid as lidar_grid
    from slam.errors import SlamError

    bag, trajectory, T_base_lidar = sim_bag
    parent, real = os.getpid(), lidar_grid._observe_chunk

    def dies_in_the_worker(job, reader, start_s, end_s):
        if os.getpid() != parent:
            os._exit(3)
        return real(job, reader, start_s, end_s)

    monkeypatch.setattr(lidar_grid, "_observe_chunk", dies_in_the_worker)
    with pytest.raises(SlamError, match="^the grid worker process ended without handing over its scans$"):
        lidar_grid.grid_pass(bag, "/points", trajectory, T_base_lidar, MapBuilder(), 0.5, False, workers=2)


def test_precompile_runs_every_grid_kernel():
    # In a fresh interpreter: in this one earlier tests may already hold the kernels in memory, and
    # a kernel that is neither loaded nor compiled again reads "not run".
    done = subprocess.run([sys.executable, "-m", "mapping.precompile"], capture_output=True, text=True, check=True)
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert set(report) == {"window_cells", "fan_pixels", "draw_beams", "mark_hits", "mask_runs", "apply_runs",
                           "all_finite", "condense", "returns", "fill_far", "cells_read",
                           "trinary_cells", "refresh_bits", "any_in_blocks", "carry_changes", "fill_outside",
                           "clear_stranded_free", "label_extents", "erase_labels", "label_neighbours", "paint_labels"}
    assert set(report.values()) <= {"loaded", "compiled"}, report


def test_poses_at_stamps_use_the_knots_around_them_with_the_numbers_of_all_knots():
    from scipy.spatial.transform import Rotation

    from slam.deskew import interpolate_poses, poses_at_ns

    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 5, 400):
        stamps = 1_700_000_000_000_000_000 + np.cumsum(rng.integers(1, 20_000_000, n)).astype(np.int64)
        poses = np.tile(np.eye(4), (n, 1, 1))
        poses[:, :3, :3] = Rotation.from_rotvec(rng.normal(0.0, 1.0, (n, 3))).as_matrix()
        poses[:, :3, 3] = rng.normal(0.0, 10.0, (n, 3))
        for _ in range(40):
            lo = int(rng.choice(stamps)) + int(rng.integers(-50_000_000, 50_000_000))
            times = np.append(np.linspace(lo, lo + 100_000_000, 16).astype(np.int64), rng.choice(stamps, 2))
            for t in (times, times - 10 ** 12, times + 10 ** 12, stamps[[0]], stamps[[-1]]):
                everything = interpolate_poses((stamps - stamps[0]) * 1e-9, poses, (t - stamps[0]) * 1e-9)
                np.testing.assert_array_equal(poses_at_ns(stamps, poses, t), everything)


def test_the_steep_cell_test_by_the_lowest_cell_within_each_distance_is_the_reference_on_random_grids():
    from test_projection_kernels import reference_reject_steep_cells

    from mapping.config import ProjectionConfig
    from mapping.projection import _reject_steep_cells

    rng = np.random.default_rng(5)
    for trial in range(300):
        cfg = ProjectionConfig(max_ground_slope=float(rng.choice([0.05, 0.25, 1.0])),
                               ground_window_cells=int(rng.integers(1, 5)))
        shape = tuple(int(v) for v in rng.integers(1, 40, 2))
        z = rng.normal(0.0, float(rng.choice([0.02, 0.2, 1.0])), shape).round(int(rng.integers(1, 4)))  # ties too
        z[rng.random(shape) < rng.choice([0.0, 0.3, 0.8])] = np.nan
        np.testing.assert_array_equal(_reject_steep_cells(z, 0.5, cfg), reference_reject_steep_cells(z, 0.5, cfg))


def test_gaps_filled_for_the_wanted_cells_only_are_the_full_filling_there():
    from mapping.gap_fill import fill_gaps

    rng = np.random.default_rng(6)
    for _ in range(300):
        shape = tuple(int(v) for v in rng.integers(1, 60, 2))
        accepted = rng.random(shape) < rng.choice([0.003, 0.02, 0.1, 0.5])
        accepted[rng.integers(shape[0]), rng.integers(shape[1])] = True
        z = np.where(accepted, rng.normal(0.0, 0.5, shape), np.nan)
        wanted = rng.random(shape) < rng.choice([0.01, 0.2, 1.0])
        full, some = fill_gaps(z, accepted), fill_gaps(z, accepted, wanted)
        np.testing.assert_array_equal(some[wanted], full[wanted])
        assert np.isfinite(full).all()


def test_heights_with_the_far_cells_filled_for_the_points_that_read_them_are_those_on_the_full_ground(sim_bag):
    from datasets.bags import BagReader
    from mapping import projection
    from slam.map_pipeline import deskewed_points

    bag, trajectory, T_base_lidar = sim_bag
    cfg = MappingConfig().projection
    projection.load_far_fill()  # what the precompile and the live warm-up load
    loaded = {k: list(projection.__dict__[k].signatures) for k in ("_fill_far", "_cells_read")}
    far_points = 0
    with BagReader(bag) as reader:
        for k, (_, scan) in enumerate(reader.records(["/points"])):
            if k % 25:
                continue
            points, T_world_lidar, T_world_base = deskewed_points(scan, trajectory, T_base_lidar)
            points = np.ascontiguousarray(points[np.isfinite(points).all(axis=1)])
            under = T_world_base[:3, 3] - T_world_base[:3, 2] * cfg.base_height_m
            index, height = projection.in_range_heights(points, T_world_lidar[:3, 3], under, cfg, 25.0)
            ground = projection._ground_of(points, index, under, cfg)
            expected = points[index, 2] - ground.height_at(points[index, :2])
            np.testing.assert_array_equal(height, expected)
            # the points whose heights need the nearest-cell fill (beyond the convolution's reach)
            z_low, accepted, (x0, y0), cell = projection._ground_cells(points, index, under, cfg)
            near = projection.fill_gaps(z_low, accepted, np.zeros(z_low.shape, np.bool_))
            far_points += int(np.isnan(projection._heights_above(points, index, near, x0, y0, cell)).sum())
    assert far_points > 0
    # the scans' far fill ran the loaded signatures: nothing compiled or loaded on a real scan
    assert {k: list(projection.__dict__[k].signatures) for k in loaded} == loaded
