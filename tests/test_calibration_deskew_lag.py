"""The LiDAR-only odometry's poses trail each change of the turn rate by its deskewing scheme
(calibration/deskew_lag.py); the calibration turns them back into sweep-end poses."""

import numpy as np
import pytest

from calibration.config import lidar_only_odometry
from calibration.deskew_lag import deskews_twice, sweep_end_poses
from calibration.streams import PoseStream, log_so3
from datasets.transforms import exp_so3

SWEEP_S = 0.1
RADIUS_M = 0.25  # the LiDAR ahead of the axis it spins about


def _yaw(t):
    """A spin from rest: from 2 s the rate rises as a smoothstep 0 -> 0.6 rad/s over 0.4 s (up to 2.25 rad/s^2)."""
    u = np.clip((t - 2.0) / 0.4, 0.0, 1.0)
    return 0.6 * 0.4 * (u**3 - 0.5 * u**4) + 0.6 * np.maximum(t - 2.4, 0.0)


def _poses(yaw, t):
    R = exp_so3(np.column_stack([np.zeros_like(yaw), np.zeros_like(yaw), yaw]))
    p = RADIUS_M * np.column_stack([np.cos(yaw), np.sin(yaw), np.zeros_like(yaw)])
    return R, p


def _odometry(t):
    """The odometry's sweep poses by its scheme: each sweep's mean fixed by the registration, from the
    constant-velocity guess, deskewed twice (x = x_hyp / 2 + m_k - x_{k-1} / 2 each time)."""
    fine = [np.linspace(a, b, 401) for a, b in zip(t - SWEEP_S, t)]
    mean_yaw = np.array([_yaw(s).mean() for s in fine])
    mean_p = np.array([_poses(_yaw(s), s)[1].mean(axis=0) for s in fine])
    yaw, p = _yaw(t[:2]).tolist(), list(_poses(_yaw(t[:2]), t[:2])[1])
    for k in range(2, len(t)):
        hyp_yaw, hyp_p = 2 * yaw[-1] - yaw[-2], 2 * p[-1] - p[-2]
        for _ in range(2):
            hyp_yaw = hyp_yaw / 2 + mean_yaw[k] - yaw[-1] / 2
            hyp_p = hyp_p / 2 + mean_p[k] - p[-1] / 2
        yaw.append(hyp_yaw)
        p.append(hyp_p)
    R, _ = _poses(np.array(yaw), t)
    return PoseStream(t, R, np.array(p), "lidar_link")


def _errors_mrad_mm(poses, t):
    R, p = _poses(_yaw(t), t)
    rot = 1e3 * np.linalg.norm(log_so3(np.swapaxes(R, 1, 2) @ poses.R_world_sensor), axis=1)
    return rot, 1e3 * np.linalg.norm(poses.p_world_sensor - p, axis=1)


def test_the_odometrys_scheme_trails_a_spin_start_and_the_sweep_end_rotations_far_less():
    t = np.arange(1, 41) * SWEEP_S
    odometry = _odometry(t)
    rot, pos = _errors_mrad_mm(odometry, t)
    assert rot.max() > 6.0 and pos.max() > 1.5          # 6.1 mrad and 1.5 mm behind at 2.2 s
    assert pos[-8:].min() > 0.2                         # and inside the circle of a steady spin (0.22 mm)
    ends = sweep_end_poses(odometry)
    rot, _ = _errors_mrad_mm(ends, t)
    # left: the rate's smoothstep is not quadratic over three sweeps at its corners (1.16 mrad at 2.4 s)
    assert rot.max() < 1.2
    assert rot[-8:-1].max() < 1e-6
    np.testing.assert_array_equal(ends.p_world_sensor, odometry.p_world_sensor)  # positions: the odometry's


def test_a_steady_turn_at_a_steady_speed_is_left_as_it_is():
    # its own scheme's fixed point: the linear interpolation is the motion
    t = np.arange(30, 60) * SWEEP_S
    R, _ = _poses(_yaw(t), t)
    p = np.outer(t, [0.6, -0.1, 0.02])
    out = sweep_end_poses(PoseStream(t, R, p, "lidar_link"))
    np.testing.assert_allclose(out.R_world_sensor, R, atol=1e-12)
    np.testing.assert_allclose(out.p_world_sensor, p, atol=1e-12)


def test_poses_next_to_a_dropped_sweep_stay_the_odometrys():
    t = np.delete(np.arange(1, 41) * SWEEP_S, 20)      # the sweep at 2.1 s dropped
    odometry = _odometry(t)
    out = sweep_end_poses(odometry)
    # pose k reads k-3 .. k+1: those whose intervals include the 0.2 s one are kept
    kept = [19, 20, 21, 22]
    np.testing.assert_array_equal(out.R_world_sensor[kept], odometry.R_world_sensor[kept])
    np.testing.assert_array_equal(out.p_world_sensor[kept], odometry.p_world_sensor[kept])
    assert not np.array_equal(out.R_world_sensor[23], odometry.R_world_sensor[23])


def test_too_few_poses_are_returned_as_they_are():
    t = np.arange(1, 5) * SWEEP_S
    odometry = _odometry(t)
    assert sweep_end_poses(odometry) is odometry


@pytest.mark.parametrize("change, expected", [(None, True), ("redeskew", False), ("imu", False), ("wheels", False)])
def test_only_the_calibrations_own_odometry_scheme_is_undone(change, expected):
    cfg = lidar_only_odometry()
    if change == "redeskew":
        cfg.scan.redeskew_m = 0.05  # sweeps deskewed again only after large corrections
    elif change == "imu":
        cfg.use_imu = True
    elif change == "wheels":
        cfg.use_wheel_odometry = True
    assert deskews_twice(cfg) is expected


def _spin_start_errors_mrad(traj, truth, lo_s=1.9, hi_s=2.8):
    """Rotation errors (mrad) of the poses from lo_s to hi_s after the first, relative to the pose at lo_s."""
    from scipy.spatial.transform import Rotation, Slerp

    t = (traj.stamps_ns - traj.stamps_ns[0]) * 1e-9
    keep = (t >= lo_s) & (t <= hi_s)
    R = traj.poses[keep, :3, :3]
    G = Slerp((truth.stamps_ns - traj.stamps_ns[0]) * 1e-9, Rotation.from_matrix(truth.poses[:, :3, :3]))(t[keep]).as_matrix()
    dR, dG = np.swapaxes(R[0], 0, 1) @ R, np.swapaxes(G[0], 0, 1) @ G
    return 1e3 * np.linalg.norm(log_so3(np.swapaxes(dG, 1, 2) @ dR), axis=1)


def test_the_lidar_odometrys_poses_trail_a_real_spin_start_and_the_sweep_end_poses_less():
    # the 15 s calibration drive (seed 0): still for 2 s, then a spin from rest to 0.57 rad/s in 0.4 s
    from calibration.inputs import pose_stream
    from calibration.segments import Segment, run_segment
    from datasets.bags import BagReader
    from datasets.records import Trajectory
    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum

    folder = cached_run("calibration", 15.0, 0)
    with BagReader(folder / "bag") as reader:
        topic = reader.find_topic("lidar", None)
    run = run_segment(folder / "bag", lidar_only_odometry(), topic, Segment(None, None))
    odometry = Trajectory(run.stamps_ns, run.poses, run.frame, run.body)
    ends = sweep_end_poses(pose_stream(odometry, int(run.stamps_ns[0])))
    poses = run.poses.copy()
    poses[:, :3, :3], poses[:, :3, 3] = ends.R_world_sensor, ends.p_world_sensor
    truth = read_tum(folder / "ground_truth_lidar_link.tum")
    before = _spin_start_errors_mrad(odometry, truth)
    after = _spin_start_errors_mrad(Trajectory(run.stamps_ns, poses, run.frame, run.body), truth)
    # from 1.9 s: 7.4 / 8.7 / 6.2 mrad behind at 2.0-2.2 s, then 2.1 / 2.8 / 3.5 (the rest of the
    # odometry's trailing is not its deskewing's)
    assert before.max() > 7.0
    assert after.max() < 4.2
