"""`slam.deskew`: the odometry's sweep (knots across the sweep) and the grid's (a whole trajectory)
go through the same bucketing; each undoes a known motion within what its bucket spacing allows."""

import numpy as np
import pytest

from datasets.transforms import from_xyz_rpy, invert
from slam.deskew import deskew, deskew_along
from tests.conftest import slerp_formula

SPEED_MPS, YAW_RATE_RADPS, SWEEP_NS = 1.0, 0.5, 100_000_000
T_BASE_LIDAR = from_xyz_rpy(0.3, -0.1, 1.2, 0.01, -0.02, 0.3)
T0_NS = 1_700_000_000_000_000_000


def pose_at(t_s):
    """Base pose on a circle driven at SPEED_MPS, turning at YAW_RATE_RADPS (exact, not interpolated)."""
    yaw = YAW_RATE_RADPS * t_s
    r = SPEED_MPS / YAW_RATE_RADPS
    return from_xyz_rpy(r * np.sin(yaw), r * (1.0 - np.cos(yaw)), 0.0, 0.0, 0.0, yaw)


@pytest.fixture(scope="module")
def sweep():
    """A 100 Hz trajectory over 2 s, and one sweep 1.0-1.1 s in: world points (N, 3) within 15 m
    and what the LiDAR saw of each at its own stamp."""
    rng = np.random.default_rng(7)
    traj_ns = T0_NS + np.arange(0, 2_000_000_000 + 1, 10_000_000, dtype=np.int64)
    traj = np.stack([pose_at((t - T0_NS) * 1e-9) for t in traj_ns])
    start_ns = T0_NS + 1_000_000_000
    stamps = start_ns + np.sort(rng.integers(0, SWEEP_NS + 1, 20000)).astype(np.int64)
    stamps[[0, -1]] = start_ns, start_ns + SWEEP_NS
    world = pose_at(1.0)[:3, 3] + rng.uniform(-15, 15, (len(stamps), 3)) * [1, 1, 0.2]
    seen = np.empty_like(world)
    for k, t in enumerate(stamps):
        T_world_lidar = pose_at((t - T0_NS) * 1e-9) @ T_BASE_LIDAR
        seen[k] = invert(T_world_lidar)[:3, :3] @ world[k] + invert(T_world_lidar)[:3, 3]
    return traj_ns, traj, stamps, world, seen


@pytest.mark.parametrize("buckets", [16, 1024])
def test_a_sweep_deskewed_along_a_trajectory_lands_on_the_world_points_within_its_bucket_spacing(sweep, buckets):
    traj_ns, traj, stamps, world, seen = sweep
    points, T_at = deskew_along(traj_ns, traj, seen, stamps, T_BASE_LIDAR, buckets, int(stamps[0]))
    # A point takes the pose of the nearest bucket, at most half a spacing away: the travel and the
    # turn of the farthest point (~21 m) in that time, plus the 100 Hz chords of the arc (~1e-5 m).
    half_s = SWEEP_NS * 1e-9 / (buckets - 1) / 2
    bound = SPEED_MPS * half_s + YAW_RATE_RADPS * half_s * np.linalg.norm(seen, axis=1).max() + 1e-4
    error = np.linalg.norm(points - world, axis=1)
    assert bound / 4 < error.max() < bound  # the spacing, not something else, sets the error
    np.testing.assert_allclose(T_at, pose_at(1.0), atol=1e-5)  # the pose at the scan stamp


def test_the_odometry_deskew_and_the_trajectory_deskew_agree_on_the_same_knots(sweep):
    traj_ns, traj, stamps, world, seen = sweep
    along, _ = deskew_along(traj_ns, traj, seen, stamps, T_BASE_LIDAR, 16, int(stamps[0]))
    window = (traj_ns >= stamps[0] - 20_000_000) & (traj_ns <= stamps[-1] + 20_000_000)
    body = deskew(seen, stamps, traj_ns[window], traj[window], np.eye(4), T_BASE_LIDAR, buckets=16)
    # The trajectory's bucket times are spread over epoch-sized nanosecond stamps in float64, whose
    # values lie 256 ns apart at 1.7e18: up to that off the odometry's, counted from the first knot.
    bound = 256e-9 * (SPEED_MPS + YAW_RATE_RADPS * np.linalg.norm(seen, axis=1).max())
    assert np.abs(along - body).max() < bound


def test_fewer_buckets_leave_a_larger_smear_and_the_default_is_the_odometry_s(sweep):
    traj_ns, traj, stamps, world, seen = sweep
    window = (traj_ns >= stamps[0] - 20_000_000) & (traj_ns <= stamps[-1] + 20_000_000)
    args = (seen, stamps, traj_ns[window], traj[window], np.eye(4), T_BASE_LIDAR)
    errors = {b: np.linalg.norm(deskew(*args, buckets=b) - world, axis=1).max() for b in (4, 16, 1024)}
    assert errors[4] > 3 * errors[16] > 3 * 10 * errors[1024]
    np.testing.assert_array_equal(deskew(*args), deskew(*args, buckets=1024))


def test_the_compiled_interpolation_gives_the_numpy_formula_s_numbers_to_the_bit():
    from scipy.spatial.transform import Rotation

    from slam.deskew import interpolate_poses

    rng = np.random.default_rng(3)
    for case in range(600):
        k = int(rng.integers(2, 25))
        knots = np.sort(rng.uniform(0.0, 0.1, k)) if case % 2 else np.arange(k) * 0.005
        poses = np.tile(np.eye(4), (k, 1, 1))
        # tiny, sweep-sized, large and near-half-turn steps; every 5th set not quite rotations
        # (scipy orthogonalises those itself)
        scale = [1e-10, 1e-3, 0.05, 1.0, 3.0][case % 5]
        poses[:, :3, :3] = Rotation.from_rotvec(rng.normal(size=(k, 3)) * scale).as_matrix()
        if case % 5 == 4:
            poses[:, :3, :3] *= 1.0 + 1e-9
        poses[:, :3, 3] = rng.normal(size=(k, 3))
        times = np.concatenate([rng.uniform(-0.01, 0.11, 40), knots[rng.integers(0, k, 4)], knots[[0, -1]]])
        np.testing.assert_array_equal(interpolate_poses(knots, poses, times), slerp_formula(knots, poses, times))


def test_the_bucket_poses_go_to_the_sweep_s_frames_as_numpy_s_products_to_the_bit():
    from slam.deskew import _product

    rng = np.random.default_rng(5)
    for buckets in (2, 16, 1024):
        T = np.tile(np.eye(4), (buckets, 1, 1))
        T[:, :3, :] = rng.normal(size=(buckets, 3, 4)) * [1.0, 1.0, 1.0, 50.0]
        T_left, T_right = invert(from_xyz_rpy(*rng.normal(size=6))), T_BASE_LIDAR
        np.testing.assert_array_equal(_product(T_left, T, T_right), (T_left @ T) @ T_right)
        np.testing.assert_array_equal(_product(None, T, T_right), T @ T_right)
