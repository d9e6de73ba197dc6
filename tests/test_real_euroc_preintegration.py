"""EuRoC V1_02: the odometry's GTSAM preintegration, run on a real ADIS16448 from the Vicon state.

Body frame = IMU frame (T_BS is the identity), gravity along -z of the Vicon world, so the
z-up parameters of `slam.preintegration.combined_params` apply unchanged.
"""

import numpy as np
import pytest

from datasets.euroc import read_euroc, read_ground_truth
from slam.config import ImuConfig
from slam.preintegration import combined_params, preintegrate
from tests.conftest import require_file

WINDOW_NS = 1_000_000_000
STRIDE_SAMPLES = 20  # a window starts every 0.1 s of the 200 Hz ground truth: overlapping windows


@pytest.fixture(scope="module")
def windows(shared_data):
    """Per 1 s window: position error (m) and rotation error (deg) of the prediction at its end."""
    import gtsam

    root = require_file(shared_data / "euroc_v102")
    sequence = read_euroc(root)
    truth = read_ground_truth(require_file(root / "evo_full_gt" / "V102_groundtruth.csv"))
    noise = sequence.noise
    assert np.allclose(noise.T_body_sensor, np.eye(4))
    # g = 9.81 m/s^2 as EuRoC evaluations take it; the noise only shapes the covariance, not the prediction
    params = combined_params(ImuConfig(gravity_mps2=9.81, gyro_noise=noise.gyro_noise_density,
                                       accel_noise=noise.accel_noise_density,
                                       gyro_bias_walk=noise.gyro_random_walk,
                                       accel_bias_walk=noise.accel_random_walk))
    imu, gt_stamps, gt_poses = sequence.imu, truth.trajectory.stamps_ns, truth.trajectory.poses
    last_ns = min(gt_stamps[-1], imu.stamps_ns[-1])
    first = int(np.searchsorted(gt_stamps, imu.stamps_ns[0]))
    position_m, rotation_deg = [], []
    for i in range(first, len(gt_stamps), STRIDE_SAMPLES):
        j = int(np.searchsorted(gt_stamps, gt_stamps[i] + WINDOW_NS))
        if j >= len(gt_stamps) or gt_stamps[j] > last_ns:
            break
        t0, t1 = int(gt_stamps[i]), int(gt_stamps[j])
        held = int(np.searchsorted(imu.stamps_ns, t0, side="right")) - 1
        inside = (imu.stamps_ns > t0) & (imu.stamps_ns <= t1)
        bias = gtsam.imuBias.ConstantBias(truth.accel_bias_mps2[i], truth.gyro_bias_radps[i])
        pim, _, _ = preintegrate(params, bias, imu.stamps_ns[inside], imu.gyro_radps[inside],
                                 imu.accel_mps2[inside], t0, t1, imu.gyro_radps[held], imu.accel_mps2[held])
        start = gtsam.NavState(gtsam.Pose3(gt_poses[i]), truth.velocities_mps[i])
        predicted = pim.predict(start, bias).pose().matrix()
        position_m.append(np.linalg.norm(predicted[:3, 3] - gt_poses[j][:3, 3]))
        dR = predicted[:3, :3].T @ gt_poses[j][:3, :3]
        rotation_deg.append(np.degrees(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1, 1))))
    return np.asarray(position_m), np.asarray(rotation_deg)


def test_one_second_windows_cover_the_whole_imu_overlap(windows):
    position_m, _ = windows
    assert 370 <= len(position_m) <= 390  # 39 s of overlap, a window every 0.1 s


def test_preintegration_from_the_ground_truth_state_lands_within_a_few_centimetres(windows):
    # Measured: mean 2.7 cm, 95th percentile 4.9 cm, worst 8.2 cm over 380 windows; the start
    # velocity (differentiated Vicon) explains most of it: 3 cm/s is 3 cm after 1 s.
    position_m, _ = windows
    assert position_m.mean() <= 0.03
    assert np.percentile(position_m, 95) <= 0.05
    assert position_m.max() <= 0.10


def test_preintegrated_rotation_stays_within_a_fraction_of_a_degree(windows):
    # Measured: mean 0.10 deg, worst 0.32 deg.
    _, rotation_deg = windows
    assert rotation_deg.mean() <= 0.2
    assert rotation_deg.max() <= 0.5
