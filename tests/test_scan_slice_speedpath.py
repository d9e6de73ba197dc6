"""The slice's and the grid's fast paths give today's numbers to the bit: deskewing over the poses around
the sweep equals deskewing over the whole odometry history (also where odometry stamps fall on
the sweep's first and last point stamps), and the slice's band equals `classify_band`'s, points
on and within round-off of the range bounds included; interpolating within a long trajectory
(the grid's deskewing) equals interpolating over all its knot intervals."""

import numpy as np

from datasets.records import LidarScan, Trajectory
from datasets.transforms import from_xyz_rpy
from mapping import projection
from mapping.config import ProjectionConfig
from slam.localize_inputs import deskewed_base_points, sweep_mid_ns
from slam.localize_outputs import se2_matrices
from slam.odometry_history import OdometryHistory
from tests.conftest import slerp_formula

T_BASE_LIDAR = from_xyz_rpy(0.25, 0.1, 1.15, 0.01, -0.02, 0.3)


def whole_history_deskew(scan, odometry, T_base_lidar, mid_ns):
    """The deskewing as it was: knots and poses from the whole history."""
    from slam.deskew import deskew

    lo, hi = int(scan.point_stamps_ns.min()), int(scan.point_stamps_ns.max())
    t = odometry.trajectory.stamps_ns
    inner = t[(t > lo) & (t < hi)]
    knots = np.concatenate([[lo], inner, [hi]]).astype(np.int64)
    return deskew(scan.points, scan.point_stamps_ns, knots, odometry.poses_at(knots),
                  odometry.poses_at(np.array([mid_ns]))[0], T_base_lidar)


def curving_drive(period_ns=20_000_000):
    t = np.arange(0, 3_000_000_000, period_ns, dtype=np.int64)
    s = t * 1e-9
    return OdometryHistory.of(Trajectory(t, se2_matrices(np.column_stack([1.2 * s, 0.3 * s ** 2, 0.4 * s + 0.2 * np.sin(3 * s)])),
                                         "odom"), "test")


def test_deskewing_over_the_poses_around_the_sweep_equals_the_whole_history_to_the_bit():
    rng = np.random.default_rng(4)
    track = curving_drive()
    starts = [1_000_000_000, 1_000_000_001, 1_013_000_000, 20_000_000 * 77, 2_890_000_000, 0]
    for start in starts:
        for length in (100_000_000, 80_000_000 - 1, 60_000_000):   # 60 ms: the last point on a pose
            stamps = np.sort(start + rng.integers(0, length + 1, 4000)).astype(np.int64)
            stamps[0], stamps[-1] = start, start + length
            scan = LidarScan(start, rng.uniform(-20, 20, (4000, 3)), stamps)
            for mid in (sweep_mid_ns(scan), start + length, start):
                np.testing.assert_array_equal(deskewed_base_points(scan, track, T_BASE_LIDAR, mid),
                                              whole_history_deskew(scan, track, T_BASE_LIDAR, mid))


def test_the_band_of_the_slice_is_the_obstacle_band_of_classify_band_also_at_the_range_bounds():
    cfg = ProjectionConfig()
    rng = np.random.default_rng(8)
    sensor = np.array([0.25, -0.1, 1.1])
    n = 30000
    r = rng.uniform(0.0, 30.0, n)
    # Ranges on the bounds and one or a few ulps either side of them.
    bounds = np.array([cfg.min_range_m, 25.0])
    r[:4000] = np.repeat(bounds, 2000) * (1.0 + rng.integers(-4, 5, 4000) * np.finfo(float).eps)
    a = rng.uniform(-np.pi, np.pi, n)
    z = rng.uniform(-0.5, 2.5, n) + 0.05 * np.sin(r)
    points = np.column_stack([sensor[0] + r * np.cos(a), sensor[1] + r * np.sin(a), z])
    under = np.array([0.0, 0.0, -cfg.base_height_m])
    band = projection.classify_band(points, sensor, under, cfg, 25.0)
    assert np.any(band.ranges_m == cfg.min_range_m) and np.any(band.ranges_m == 25.0)
    obstacles = projection.band_obstacles(points, sensor, under, cfg, 25.0)
    np.testing.assert_array_equal(obstacles, np.flatnonzero(band.obstacle))
    assert obstacles.size > 5000


def test_interpolating_within_a_long_trajectory_uses_its_few_intervals_with_the_same_numbers():
    from slam.deskew import interpolate_poses

    track = curving_drive(period_ns=10_000_000)
    knots_s, poses = (track.trajectory.stamps_ns - track.trajectory.stamps_ns[0]) * 1e-9, track.trajectory.poses
    rng = np.random.default_rng(2)
    for _ in range(50):
        lo = rng.uniform(-0.2, 3.0)
        times = np.append(np.linspace(lo, lo + 0.1, 16), rng.uniform(lo - 0.05, lo + 0.15, 5))
        for t in (times, knots_s[rng.integers(0, len(knots_s), 7)], np.array([knots_s[-1]]), np.zeros(0)):
            np.testing.assert_array_equal(interpolate_poses(knots_s, poses, t), slerp_formula(knots_s, poses, t))
