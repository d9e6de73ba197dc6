"""EuRoC V1_02: IMU counts and rate, ground truth conventions checked against the IMU itself and evo."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from datasets.errors import DatasetError
from datasets.euroc import read_euroc, read_ground_truth, read_imu, read_imu_noise
from datasets.trajectory_io import associate
from tests.conftest import require_file

IMU_HEADER = "#timestamp [ns],w_RS_S_x,w_RS_S_y,w_RS_S_z,a_RS_S_x,a_RS_S_y,a_RS_S_z\n"


@pytest.fixture(scope="module")
def sequence(shared_data):
    return read_euroc(require_file(shared_data / "euroc_v102"))


@pytest.fixture(scope="module")
def full_ground_truth(shared_data):
    return read_ground_truth(require_file(shared_data / "euroc_v102" / "evo_full_gt" / "V102_groundtruth.csv"))


def test_imu_has_7999_samples_at_200_hz_over_40_s(sequence):
    imu = sequence.imu
    assert imu.stamps_ns.shape == (7999,)
    assert imu.stamps_ns[0] == 1403715523912140000  # exact integer nanoseconds
    assert imu.rate_hz == pytest.approx(200.0, abs=0.5)
    assert (imu.stamps_ns[-1] - imu.stamps_ns[0]) * 1e-9 == pytest.approx(40.0, abs=0.05)
    samples = imu.samples()
    assert len(samples) == 7999 and samples[0].frame == "imu0"
    np.testing.assert_allclose(samples[0].gyro, [-0.0006981317, 0.0195476876, 0.0767944871])
    np.testing.assert_allclose(samples[0].accel, [9.218251, 0.3023717083, -3.1544724167])


def test_mean_accel_at_rest_is_gravity_along_the_ground_truth_vertical(sequence):
    imu, gt = sequence.imu, sequence.ground_truth
    first_s = imu.stamps_ns < imu.stamps_ns[0] + 500_000_000
    mean_accel = imu.accel_mps2[first_s].mean(axis=0)
    assert np.linalg.norm(mean_accel) == pytest.approx(9.81, abs=0.1)
    # Specific force at rest = R_world_imu^T (0, 0, g) + bias: only right with the csv's w,x,y,z order.
    R = gt.trajectory.poses[0, :3, :3]
    expected = R.T @ [0.0, 0.0, 9.81] + gt.accel_bias_mps2[0]
    cos_angle = mean_accel @ expected / np.linalg.norm(mean_accel) / np.linalg.norm(expected)
    assert np.degrees(np.arccos(min(cos_angle, 1.0))) < 1.0


def test_gyro_minus_bias_matches_the_ground_truth_body_rates(sequence, full_ground_truth):
    poses, stamps = full_ground_truth.trajectory.poses, full_ground_truth.trajectory.stamps_ns
    R = poses[:, :3, :3]
    body_rates = Rotation.from_matrix(np.swapaxes(R[:-1], 1, 2) @ R[1:]).as_rotvec() / (np.diff(stamps)[:, None] * 1e-9)
    mid = (stamps[:-1] + stamps[1:]) // 2
    i_imu, i_gt = associate(sequence.imu.stamps_ns, mid, 3_000_000)
    assert i_imu.size > 7000
    gyro = sequence.imu.gyro_radps[i_imu] - full_ground_truth.gyro_bias_radps[i_gt]
    rms_diff = np.sqrt(np.mean(np.sum((gyro - body_rates[i_gt]) ** 2, axis=1)))
    rms_gyro = np.sqrt(np.mean(np.sum(gyro ** 2, axis=1)))
    assert rms_gyro > 0.3               # the MAV really turns
    assert rms_diff < 0.1 and rms_diff < 0.15 * rms_gyro


def test_ground_truth_matches_evo_and_the_full_rate_file(sequence, full_ground_truth, shared_data):
    from evo.tools import file_interface

    gt = sequence.ground_truth
    assert len(gt.trajectory) == 3340 and gt.trajectory.frame == "world"
    assert gt.velocities_mps.shape == gt.gyro_bias_radps.shape == gt.accel_bias_mps2.shape == (3340, 3)
    np.testing.assert_allclose(gt.gyro_bias_radps[0], [-0.002153, 0.020744, 0.075806])
    np.testing.assert_allclose(gt.accel_bias_mps2[0], [-0.013337, 0.103464, 0.093086])
    evo_traj = file_interface.read_euroc_csv_trajectory(str(shared_data / "euroc_v102" / "mav0" / "gt0" / "data.csv"))
    np.testing.assert_allclose(gt.trajectory.positions_xyz, evo_traj.positions_xyz, atol=1e-12)
    np.testing.assert_allclose(gt.trajectory.poses, evo_traj.poses_se3, atol=1e-6)
    # The 40 Hz file is a subsample of the 200 Hz one (stamps rounded to 10 us).
    i_sub, i_full = associate(gt.trajectory.stamps_ns, full_ground_truth.trajectory.stamps_ns, 10_000)
    assert i_sub.size == 3340
    np.testing.assert_allclose(gt.trajectory.positions_xyz, full_ground_truth.trajectory.positions_xyz[i_full], atol=1e-6)
    # Velocity is the derivative of position in the world frame.
    p, t = full_ground_truth.trajectory.positions_xyz, full_ground_truth.trajectory.stamps_ns * 1e-9
    finite_diff = np.diff(p, axis=0) / np.diff(t)[:, None]
    mid_v = 0.5 * (full_ground_truth.velocities_mps[1:] + full_ground_truth.velocities_mps[:-1])
    assert np.median(np.linalg.norm(finite_diff - mid_v, axis=1)) < 0.05
    assert full_ground_truth.trajectory.length_m == pytest.approx(75.9, abs=0.5)


def test_sensor_yaml_gives_the_adis16448_noise(sequence):
    noise = sequence.noise
    assert noise.gyro_noise_density == pytest.approx(1.6968e-04)
    assert noise.gyro_random_walk == pytest.approx(1.9393e-05)
    assert noise.accel_noise_density == pytest.approx(2.0e-3)
    assert noise.accel_random_walk == pytest.approx(3.0e-3)
    assert noise.rate_hz == 200.0
    np.testing.assert_allclose(noise.T_body_sensor, np.eye(4))


def test_bad_euroc_files_name_the_problem(tmp_path):
    with pytest.raises(DatasetError, match=r"EuRoC sequence folder not found: .*nowhere"):
        read_euroc(tmp_path / "nowhere")
    with pytest.raises(DatasetError, match=r"no EuRoC IMU file \(looked for mav0/imu0/data.csv\)"):
        read_euroc(tmp_path)
    csv = tmp_path / "imu.csv"
    csv.write_text(IMU_HEADER + "100,0,0,0,0,0,9.8\n200,0,0,0,0,9.8\n")
    with pytest.raises(DatasetError, match=r"imu.csv: not an EuRoC IMU csv with 7 columns"):
        read_imu(csv)
    csv.write_text(IMU_HEADER + "200,0,0,0,0,0,9.8\n100,0,0,0,0,0,9.8\n")
    with pytest.raises(DatasetError, match=r"imu.csv: timestamps do not increase at data row 2"):
        read_imu(csv)
    gt = tmp_path / "gt.csv"
    gt.write_text("#t\n" + "100," + ",".join(["0"] * 3 + ["2", "0", "0", "0"] + ["0"] * 9) + "\n")
    with pytest.raises(DatasetError, match=r"gt.csv: quaternion of data row 1 has norm 2.0000, not 1"):
        read_ground_truth(gt)
    yaml_path = tmp_path / "sensor.yaml"
    yaml_path.write_text("%YAML:1.0\ngyroscope_noise_density: 1e-4\n")
    with pytest.raises(DatasetError, match=r"sensor.yaml: missing gyroscope_random_walk, accelerometer_noise_density"):
        read_imu_noise(yaml_path)
