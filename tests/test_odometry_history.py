"""slam.odometry_history.OdometryHistory: the one odometry history of the offline inputs, the live
window and the navigation loop."""

import numpy as np
import pytest

from datasets.records import Trajectory, WheelOdometry
from slam.localize_outputs import planar, se2_matrices
from slam.odometry_history import ADDED, DUPLICATE, TOO_OLD, OdometryHistory

MS = 1_000_000


def pose(x, y, yaw):
    return se2_matrices(np.array([[x, y, yaw]]))[0]


def test_a_pose_between_two_is_linear_in_translation_and_turns_the_short_way_across_pi():
    history = OdometryHistory(window_s=None)
    history.insert(0, pose(0.0, 0.0, np.radians(170.0)))
    history.insert(100 * MS, pose(1.0, -2.0, np.radians(-170.0)))
    np.testing.assert_allclose(history.at(25 * MS), [0.25, -0.5, np.radians(175.0)], atol=1e-12)
    np.testing.assert_allclose(abs(history.at(50 * MS)[2]), np.pi, atol=1e-12)


def test_queries_beyond_either_end_hold_the_end_pose_and_are_not_covered():
    history = OdometryHistory.of(Trajectory(np.array([100, 200]) * MS, se2_matrices(np.array([[0, 0, 0], [1, 0, 0.5]])),
                                            "odom"), "test", max_gap_ns=60 * MS)
    np.testing.assert_allclose(history.at(0), [0, 0, 0])
    np.testing.assert_allclose(history.at(900 * MS), [1, 0, 0.5])
    # Inside the span but 70 ms from the nearest pose is not covered at a 60 ms gap; 50 ms is.
    np.testing.assert_array_equal(history.covers(np.array([50, 150, 100, 250]) * MS), [False, True, True, False])
    assert not OdometryHistory.of(Trajectory(np.array([0, 200]) * MS, se2_matrices(np.zeros((2, 3))), "odom"), "gap",
                                  max_gap_ns=60 * MS).covers([100 * MS])[0]


def test_a_bounded_window_keeps_its_last_seconds_in_order_and_says_what_it_refused():
    history = OdometryHistory(window_s=1.0)
    for k in (0, 2, 1, 5, 4):                                     # out of order within the window
        assert history.insert(k * 100 * MS, pose(0.1 * k, 0, 0)) == ADDED
    assert history.insert(200 * MS, pose(9, 9, 0)) == DUPLICATE
    assert history.stamps_ns == [0, 100 * MS, 200 * MS, 400 * MS, 500 * MS]
    assert history.add(WheelOdometry(1400 * MS, pose(1.4, 0, 0))) == ADDED
    assert history.stamps_ns == [400 * MS, 500 * MS, 1400 * MS]   # what lies 1 s before the newest goes
    assert history.insert(300 * MS, pose(0.3, 0, 0)) == TOO_OLD
    np.testing.assert_allclose(history.at(450 * MS), [0.45, 0, 0])


def test_the_offline_history_keeps_the_first_of_repeated_stamps_and_the_part_around_a_scan():
    stamps = np.array([0, 100, 100, 200, 300, 400]) * MS
    poses = se2_matrices(np.column_stack([np.arange(6.0), np.zeros(6), np.zeros(6)]))
    history = OdometryHistory.of(Trajectory(stamps, poses, "odom"), "burst")
    assert history.stamps_ns == [0, 100 * MS, 200 * MS, 300 * MS, 400 * MS]
    np.testing.assert_allclose(planar(history.poses_at([100 * MS])[0]), [1, 0, 0])
    part = history.between(150 * MS, 250 * MS)
    assert part.stamps_ns == [100 * MS, 200 * MS, 300 * MS]
    np.testing.assert_allclose(part.at(250 * MS), history.at(250 * MS))


def test_an_empty_history_refuses_to_interpolate_by_name():
    with pytest.raises(ValueError, match="live odometry: no pose to interpolate"):
        OdometryHistory(source="live odometry").at(0)


def _numpy_poses_at(t, poses, s):
    """The interpolation as numpy writes it: R_j Exp(f log(R_j^T R_j+1)), translation linear."""
    from scipy.spatial.transform import Rotation

    from datasets.transforms import exp_so3

    s = np.clip(s, t[0], t[-1])
    j = np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 2)
    f = ((s - t[j]) / (t[j + 1] - t[j]).astype(np.float64))[:, None]
    R = np.einsum("kji,kjl->kil", poses[j, :3, :3], poses[j + 1, :3, :3])
    skew = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1)
    norm = np.linalg.norm(skew, axis=-1)
    angle = np.arctan2(0.5 * norm, 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0))
    steps = skew * np.where(norm > 1e-12, angle / np.maximum(norm, 1e-300), 0.5)[:, None]
    near_pi = angle > np.pi - 1e-3
    steps[near_pi] = Rotation.from_matrix(R[near_pi]).as_rotvec()
    out = np.tile(np.eye(4), (len(s), 1, 1))
    out[:, :3, :3] = poses[j, :3, :3] @ exp_so3(steps * f)
    out[:, :3, 3] = poses[j, :3, 3] + (poses[j + 1, :3, 3] - poses[j, :3, 3]) * f
    return out


def test_the_compiled_interpolation_is_numpys_to_the_bit_across_small_large_and_half_turn_steps():
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    for trial in range(60):
        k = int(rng.integers(2, 10))
        if trial % 3 == 0:      # planar, steps up to and through a half turn, repeated poses
            yaws = np.cumsum(rng.choice([0.0, 1e-9, 1e-3, 0.5, np.pi - 1e-4, np.pi], k))
            poses = se2_matrices(np.column_stack([rng.normal(size=k), rng.normal(size=k), yaws]))
        else:                   # 3D: random rotations, or small steps about a tilted axis
            rotvecs = Rotation.random(k, rng=rng).as_rotvec() if trial % 3 == 1 else \
                rng.normal(size=(k, 3)) * 1e-4 + [0.1, 0.0, 0.3]
            poses = np.tile(np.eye(4), (k, 1, 1))
            poses[:, :3, :3], poses[:, :3, 3] = Rotation.from_rotvec(rotvecs).as_matrix(), rng.normal(size=(k, 3))
        t = np.sort(rng.choice(10**9, k, replace=False)).astype(np.int64) + 10**18
        s = np.concatenate([rng.integers(t[0] - 10**7, t[-1] + 10**7, 20), t])
        got = OdometryHistory.of(Trajectory(t, poses, "odom"), "test").poses_at(s)
        want = _numpy_poses_at(t, poses, s)
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(np.signbit(got), np.signbit(want))
