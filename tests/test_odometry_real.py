"""Odometry and preintegration on the shared real data: KITTI frames, Ouster bags, EuRoC."""

import numpy as np
import pytest

from datasets.records import Trajectory
from datasets.transforms import invert
from slam.config import ImuConfig, OdometryConfig
from slam.pipeline import run_odometry
from slam.preintegration import combined_params, predict_from_state
from tests.conftest import require_file


@pytest.fixture(scope="module")
def kitti_run(shared_data):
    from datasets.kitti import read_kitti_frames
    from slam.lio import LioOdometry

    frames = read_kitti_frames(require_file(shared_data / "kitti_frames"))
    odo = LioOdometry(OdometryConfig(), T_base_lidar=np.eye(4), T_base_imu=None)
    for scan in frames.scans():
        odo.step(scan)
    stamps, poses = odo.trajectory_body()
    return Trajectory(stamps, poses, "velodyne"), frames.reference


def test_kitti_frames_lidar_only_end_point_drift_is_within_two_percent_of_the_distance(kitti_run):
    est, ref = kitti_run
    distance_m = ref.length_m
    drift_m = np.linalg.norm(est.poses[-1, :3, 3] - ref.poses[-1, :3, 3])
    assert distance_m > 20.0
    assert drift_m <= 0.02 * distance_m


def test_kitti_frames_per_frame_relative_error_is_a_few_centimetres(kitti_run):
    from datasets.metrics import rpe

    est, ref = kitti_run
    per_frame = rpe(est, ref, delta=1, unit="frames")
    assert per_frame["trans_rmse_m"] < 0.05
    assert per_frame["rot_rmse_deg"] < 0.3


def test_the_ouster_os1_capture_runs_over_its_three_scans_lidar_only_with_a_warning(shared_data):
    from datasets.trajectory_io import read_kitti

    bag = require_file(shared_data / "ouster" / "OS-1-128_lb_n3_converted.bag")
    result = run_odometry(bag)
    assert len(result.trajectory) == 3
    assert result.mode == "lidar"
    assert any("too short to initialise" in w for w in result.warnings)
    assert result.extrinsics["T_base_imu"] == "/tf_static"
    ref = read_kitti(require_file(shared_data / "ouster" / "OS-1-128_v2.3.0_1024x10_lb_n3_poses_kitti.txt"))
    # Relative motion between the scans against the reference poses (the sensor moves ~0.25 m a scan).
    est_steps = np.linalg.norm(np.diff(result.trajectory.positions_xyz, axis=0), axis=1)
    ref_steps = np.linalg.norm(np.diff(ref.positions_xyz, axis=0), axis=1)
    np.testing.assert_allclose(est_steps, ref_steps, atol=0.05)


def test_the_ouster_os0_capture_with_imu_only_around_its_single_scan_warns_and_runs_lidar_only(shared_data):
    bag = require_file(shared_data / "ouster" / "OS-0-128-U1_converted.bag")
    result = run_odometry(bag)
    assert len(result.trajectory) == 1 and result.mode == "lidar"
    assert result.warnings == ["IMU coverage on /ouster/imu too short to initialise (8 samples over the scans): ran LiDAR-only"]
    assert result.extrinsics == {"T_base_lidar": "identity (sensor is the base)", "T_base_imu": "/tf_static"}


def test_euroc_preintegration_over_one_second_windows_lands_within_a_few_centimetres(shared_data):
    from datasets.euroc import read_euroc

    seq = read_euroc(require_file(shared_data / "euroc_v102"))
    gt, imu, noise = seq.ground_truth, seq.imu, seq.noise
    params = combined_params(ImuConfig(gyro_noise=noise.gyro_noise_density, accel_noise=noise.accel_noise_density,
                                       gyro_bias_walk=noise.gyro_random_walk, accel_bias_walk=noise.accel_random_walk,
                                       gravity_mps2=9.81))
    stamps = gt.trajectory.stamps_ns
    errors = []
    for i in range(0, len(stamps), 40):  # 40 Hz ground truth: a window a second
        j = np.searchsorted(stamps, stamps[i] + 1_000_000_000)
        if j >= len(stamps) or stamps[j] > imu.stamps_ns[-1]:  # the IMU file is shorter than the ground truth
            break
        T, _ = predict_from_state(params, gt.trajectory.poses[i], gt.velocities_mps[i], gt.gyro_bias_radps[i],
                                  gt.accel_bias_mps2[i], imu.stamps_ns, imu.gyro_radps, imu.accel_mps2,
                                  int(stamps[i]), int(stamps[j]))
        errors.append(np.linalg.norm(T[:3, 3] - gt.trajectory.poses[j][:3, 3]))
    errors = np.asarray(errors)
    print(f"EuRoC 1 s windows: median {np.median(errors):.4f} m, max {errors.max():.4f} m over {len(errors)}")
    assert len(errors) >= 30
    assert np.median(errors) < 0.03
    assert errors.max() < 0.10
