"""The inputs of `orchard-localize`: the slice of a 3D sweep, the time it stands for, deskewing,
odometry interpolation."""

import numpy as np
import pytest

from datasets.records import LaserScan2D, LidarScan, Trajectory
from datasets.transforms import from_xyz_rpy
from mapping.config import ProjectionConfig
from mapping.errors import MappingError
from mapping.scan_slice import slice_sweep
from slam.localize_inputs import deskewed_base_points, laser_mid_ns, sweep_mid_ns
from slam.odometry_history import OdometryHistory
from slam.localize_outputs import planar, se2_matrices

T_BASE_LIDAR = from_xyz_rpy(0.25, 0.0, 1.15)


def sloped_scene(rng):
    """Base-frame points: ground rising 10 % along x, a wall 6 m ahead standing 0.1..1.8 m above
    the ground, a canopy 2.6 m above the ground 3 m to the left (above the band)."""
    gx, gy = rng.uniform(-12, 12, 20000), rng.uniform(-12, 12, 20000)
    ground = np.column_stack([gx, gy, 0.1 * gx])
    wy, wz = rng.uniform(-2, 2, 3000), rng.uniform(0.1, 1.8, 3000)
    wall = np.column_stack([np.full(3000, 6.0), wy, 0.6 + wz])
    cx, cy = rng.uniform(-1, 1, 2000), rng.uniform(2.5, 3.5, 2000)
    canopy = np.column_stack([cx, cy, 0.1 * cx + 2.6])
    return np.vstack([ground, wall, canopy])


def test_the_slice_keeps_the_band_above_a_sloped_ground_and_drops_ground_and_canopy():
    points = sloped_scene(np.random.default_rng(0))
    sliced = slice_sweep(points, T_BASE_LIDAR, 5, ProjectionConfig(), bin_deg=1.0, range_max_m=25.0)
    scan = sliced.scan
    assert scan.stamp_ns == 5 and scan.ranges_m.shape == (360,)
    assert np.allclose(sliced.T_base_slice[:3, 3], [0.25, 0.0, 0.0])
    angles = scan.angles_rad
    ahead = np.abs(angles) < np.radians(10)
    # The wall lies 6 - 0.25 m ahead of the LiDAR; a bin's nearest point is at most 1 deg off axis.
    assert np.allclose(scan.ranges_m[ahead], 5.75 / np.cos(np.abs(angles[ahead]) + np.radians(0.5)), atol=0.03)
    # Ground rising 10 % (1.2 m at 12 m) and the canopy to the left are not obstacles.
    assert np.isinf(scan.ranges_m[~ahead & (np.abs(angles) > np.radians(25))]).all()
    assert sliced.band_points == pytest.approx(3000 * 1.6 / 1.7, rel=0.03)  # the wall below 0.2 m is ground


def test_an_empty_sweep_cannot_be_sliced():
    with pytest.raises(MappingError, match="empty sweep: no finite points to slice"):
        slice_sweep(np.full((3, 3), np.nan), T_BASE_LIDAR, 0, ProjectionConfig())


def test_a_sweep_stands_for_the_middle_of_its_point_stamps_and_a_laser_scan_for_its_middle_beam():
    stamps = 1_000_000_000 + np.linspace(0, 99_000_000, 100).astype(np.int64)
    scan = LidarScan(1_000_000_000, np.ones((100, 3)), stamps)
    assert sweep_mid_ns(scan) == 1_049_500_000
    laser = LaserScan2D(2_000_000_000, -1.0, 0.01, np.ones(201), 0.1, 10.0, time_increment_s=1e-4)
    assert laser_mid_ns(laser) == 2_010_000_000
    assert laser_mid_ns(LaserScan2D(7, -1.0, 0.01, np.ones(5), 0.1, 10.0)) == 7


def straight_drive(speed_mps=1.0, yaw_rate=0.0):
    t = np.arange(0, 2_000_000_000, 20_000_000, dtype=np.int64)
    yaw = yaw_rate * t * 1e-9
    x = speed_mps * t * 1e-9
    return OdometryHistory.of(Trajectory(t, se2_matrices(np.column_stack([x, 0.5 * x, yaw])), "odom"), "test")


def test_odometry_is_interpolated_at_any_stamp_and_covers_only_its_span():
    track = straight_drive(yaw_rate=0.5)
    pose = planar(track.poses_at(np.array([1_010_000_000]))[0])
    assert pose == pytest.approx([1.01, 0.505, 0.505], abs=1e-9)
    assert track.covers(np.array([0, 1_500_000_000, 1_980_000_000, 1_990_000_000])).tolist() == [True, True, True, False]


def test_deskewing_moves_every_point_into_base_link_at_the_middle_of_the_sweep():
    track = straight_drive(speed_mps=1.0, yaw_rate=0.3)
    # A wall at x = 8 m in the odom frame, seen from the moving LiDAR over 100 ms.
    n = 500
    stamps = 1_000_000_000 + np.linspace(0, 100_000_000, n).astype(np.int64)
    T_odom_base = track.poses_at(stamps)
    wall_odom = np.column_stack([np.full(n, 8.0), np.linspace(-2, 2, n), np.full(n, 1.0), np.ones(n)])
    T_lidar_odom = np.linalg.inv(T_odom_base @ T_BASE_LIDAR)
    points = np.einsum("nij,nj->ni", T_lidar_odom, wall_odom)[:, :3]
    mid = sweep_mid_ns(LidarScan(stamps[0], points, stamps))
    base = deskewed_base_points(LidarScan(stamps[0], points, stamps), track, T_BASE_LIDAR, mid)
    expected = (np.linalg.inv(track.poses_at(np.array([mid]))[0]) @ wall_odom.T).T[:, :3]
    assert np.abs(base - expected).max() < 2e-3
    # Without deskewing the same points would smear by the 10 cm driven during the sweep.
    raw = points @ T_BASE_LIDAR[:3, :3].T + T_BASE_LIDAR[:3, 3]
    assert np.abs(raw - expected).max() > 0.04


def _straight_log(speeds_mps, dt_s=0.2, heading_rad=0.7):
    """Scan odometry of a robot whose pose always moves forward by |v| dt (the sign of v lost),
    and the ODOM messages carrying v, as a log with that fault records them."""
    from datasets.records import WheelOdometry

    n = len(speeds_mps) + 1
    stamps = (np.arange(n) * dt_s * 1e9).astype(np.int64)
    travelled = np.concatenate([[0.0], np.cumsum(np.abs(speeds_mps) * dt_s)])
    poses = se2_matrices(np.column_stack([np.cos(heading_rad) * travelled, np.sin(heading_rad) * travelled,
                                          np.full(n, heading_rad)]))
    messages = [WheelOdometry(int(t - 0.05e9), T, np.array([v, 0.0, 0.0]))
                for t, T, v in zip(stamps[1:], poses[1:], speeds_mps)]
    return Trajectory(stamps, poses, "odom", "base_link"), messages


def test_odometry_that_moves_forward_while_its_velocity_reverses_is_driven_backwards():
    from slam.localize_inputs import reversals_mirrored

    speeds = np.array([0.5] * 5 + [-0.5] * 5)  # 0.5 m out, 0.5 m back: truly back at the start
    scan_odometry, messages = _straight_log(speeds)
    fixed, mirrored = reversals_mirrored(scan_odometry, messages)
    assert mirrored == 5
    xy = fixed.poses[:, :2, 3]
    np.testing.assert_allclose(np.hypot(*xy[5]), 0.5, atol=1e-12)       # the turning point
    np.testing.assert_allclose(xy[-1], [0.0, 0.0], atol=1e-12)          # back where it started
    np.testing.assert_allclose(fixed.poses[:, :3, :3], scan_odometry.poses[:, :3, :3])  # headings kept


def test_odometry_that_agrees_with_its_velocity_or_has_none_is_left_as_it_is():
    from slam.localize_inputs import reversals_mirrored

    scan_odometry, messages = _straight_log(np.array([0.5] * 6))
    assert reversals_mirrored(scan_odometry, messages) == (scan_odometry, 0)
    assert reversals_mirrored(scan_odometry, []) == (scan_odometry, 0)
    # A log that records no velocity at all (Intel: tv 0 throughout) has nothing to contradict.
    silent = [m.__class__(m.stamp_ns, m.T_odom_base) for m in messages]
    assert reversals_mirrored(scan_odometry, silent)[1] == 0
