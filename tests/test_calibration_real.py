"""Real data: EuRoC V1_02's IMU against its Vicon trajectory turned and shifted by known amounts;
the Ouster OS-1 capture, whose 0.3 s cannot determine anything and says so.

The recording has a time offset of its own: against the untouched reference the IMU comes out
+0.94 ms (mav0/gt0, 40 Hz; +0.95 ms from the 200 Hz evo file), so the shifted one gives SHIFT_S +
0.94 ms. It is the data's, not the estimator's: a gyro made from the reference's own rates at the
IMU's stamps gives the shift back within 4 us, and a plain least-squares fit of the gyro against
the reference's rates gives the same by window length (0.26 ms over 5 ms windows, 0.97-0.99 ms over
100-250 ms) and by half (+1.7 and +0.6 ms over 100-250 ms windows). The reference is EuRoC's batch
estimate from the Vicon poses and this IMU with a time offset of its own: at the turn rates the
calibration sees, its timing drifts against the gyro's by about a millisecond over the 39 s.
"""

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from calibration.cli import calibrate_app
from datasets.records import Trajectory
from datasets.trajectory_io import write_tum
from datasets.transforms import from_xyz_rpy
from tests.conftest import require_file

SHIFT_S = 0.0123
T_IMU_MOCAP = from_xyz_rpy(0.0, 0.0, 0.0, np.radians(30.0), np.radians(-10.0), np.radians(90.0))


@pytest.fixture(scope="module")
def euroc_result(shared_data, tmp_path_factory):
    from calibration.pipeline import calibrate
    from datasets.euroc import read_ground_truth

    root = require_file(shared_data / "euroc_v102")
    gt = read_ground_truth(root).trajectory
    tmp = tmp_path_factory.mktemp("euroc")
    moved = Trajectory(gt.stamps_ns + int(SHIFT_S * 1e9), gt.poses @ T_IMU_MOCAP, "world", "mocap")
    write_tum(tmp / "mocap.tum", moved)
    return calibrate(root, tmp / "out", trajectory=tmp / "mocap.tum"), tmp / "out"


def euroc_calibration(root, out, gt, shift_s):
    from calibration.pipeline import calibrate

    out.mkdir(parents=True, exist_ok=True)
    moved = Trajectory(gt.stamps_ns + int(round(shift_s * 1e9)), gt.poses @ T_IMU_MOCAP, "world", "mocap")
    write_tum(out / "mocap.tum", moved)
    return calibrate(root, trajectory=out / "mocap.tum")


def synthetic_gyro_folder(root, dst):
    """A copy of the EuRoC folder whose gyro is the 200 Hz reference's own rate (central differences,
    interpolated at the IMU's stamps) plus EuRoC's gyro bias and the sensor.yaml white noise."""
    import shutil

    from datasets.euroc import read_ground_truth

    shutil.copytree(root / "mav0", dst / "mav0")
    gt = read_ground_truth(root / "evo_full_gt" / "V102_groundtruth.csv")
    t = gt.trajectory.stamps_ns * 1e-9
    R = gt.trajectory.poses[:, :3, :3]
    rate = Rotation.from_matrix(np.einsum("kji,kjl->kil", R[:-1], R[1:])).as_rotvec() / np.diff(t)[:, None]
    imu = np.loadtxt(root / "mav0" / "imu0" / "data.csv", delimiter=",", comments="#")
    stamps = imu[:, 0].astype(np.int64)
    gyro = np.column_stack([np.interp(stamps * 1e-9, 0.5 * (t[1:] + t[:-1]), rate[:, i]) for i in range(3)])
    gyro += gt.gyro_bias_radps[0] + np.random.default_rng(0).normal(0, 1.6968e-4 * np.sqrt(200.0), gyro.shape)
    rows = [f"{s},{','.join(f'{v:.9g}' for v in np.r_[g, a])}" for s, g, a in zip(stamps, gyro, imu[:, 4:7])]
    (dst / "mav0" / "imu0" / "data.csv").write_text("#timestamp [ns],w_x,w_y,w_z,a_x,a_y,a_z\n" + "\n".join(rows) + "\n")
    return dst


def test_euroc_offset_is_the_recordings_own_plus_the_shift(shared_data, euroc_result, tmp_path):
    from datasets.euroc import read_ground_truth

    root = shared_data / "euroc_v102"
    untouched = euroc_calibration(root, tmp_path, read_ground_truth(root).trajectory, 0.0)
    shifted, _ = euroc_result
    assert 0.5e-3 < untouched.estimate.time_offset_s < 1.5e-3  # +0.94 ms
    info_sigma = float(np.sqrt(np.linalg.pinv(shifted.estimate.rotation_fit.information)[6, 6]))
    assert abs(shifted.estimate.time_offset_s - untouched.estimate.time_offset_s - SHIFT_S) <= 3 * info_sigma


def test_a_gyro_made_from_the_euroc_reference_gives_the_shift_back_within_three_sigmas(shared_data, tmp_path):
    from datasets.euroc import read_ground_truth

    root = require_file(shared_data / "euroc_v102" / "evo_full_gt" / "V102_groundtruth.csv").parents[1]
    folder = synthetic_gyro_folder(root, tmp_path / "synthetic")
    result = euroc_calibration(folder, tmp_path / "out", read_ground_truth(root).trajectory, SHIFT_S)
    sigma = result.summary["sigma"]["time_offset_s"]
    assert sigma < 1e-4  # 0.02 ms: nothing but white noise
    first, second = result.summary["time_offset_halves_s"]
    assert abs(first - second) <= 3 * np.hypot(*result.summary["time_offset_halves_sigma_s"])  # no drift here
    assert abs(result.estimate.time_offset_s - SHIFT_S) <= 3 * sigma  # measured 4 us


def test_the_euroc_offsets_drift_between_halves_widens_its_sigma_to_cover_the_error(euroc_result):
    # halves +1.76 / +0.61 ms over the shift (0.24 / 0.15 ms each): before, the one offset claimed
    # 0.127 ms against an error of 0.94 ms (7.4 sigma); scaled by the halves' spread, 0.51 ms
    result, _ = euroc_result
    first, second = np.asarray(result.summary["time_offset_halves_s"]) - SHIFT_S
    s1, s2 = result.summary["time_offset_halves_sigma_s"]
    assert first - second > 3 * np.hypot(s1, s2)
    sigma = result.summary["sigma"]["time_offset_s"]
    assert abs(result.estimate.time_offset_s - SHIFT_S) <= 2 * sigma
    assert sigma <= 1e-3  # still well inside the 2 ms target


def test_euroc_rotation_and_time_shift_are_recovered(euroc_result):
    result, _ = euroc_result
    R_true = T_IMU_MOCAP[:3, :3].T  # T_mocap_imu
    error_deg = np.degrees(np.linalg.norm(Rotation.from_matrix(result.estimate.T_lidar_imu[:3, :3].T @ R_true).as_rotvec()))
    assert error_deg <= 0.2
    assert abs(result.estimate.time_offset_s - SHIFT_S) <= 0.002


def test_euroc_rotation_error_is_within_three_reported_sigmas_per_axis(euroc_result):
    # 0.074 / -0.115 / 0.055 deg off on every part of the flight alike, with 0.021 / 0.032 / 0.020 claimed from the
    # data alone (3.5 / 3.6 / 2.8 sigma); the gyro's alignment against the IMU's frame, which no recording shows, now
    # counts: 0.037 / 0.044 / 0.036 (2.0 / 2.6 / 1.5 sigma)
    result, _ = euroc_result
    R_true = T_IMU_MOCAP[:3, :3].T
    error_deg = np.degrees(Rotation.from_matrix(result.estimate.T_lidar_imu[:3, :3] @ R_true.T).as_rotvec())  # mocap frame
    sigma_deg = result.summary["sigma"]["rotation_deg"]
    for e, s in zip(error_deg, sigma_deg):
        assert abs(e) <= 3 * s
        assert s <= 0.1  # an uncertainty that still says something


def test_euroc_gyro_bias_matches_the_ground_truth_estimate(euroc_result):
    result, _ = euroc_result
    np.testing.assert_allclose(result.estimate.gyro_bias_radps, [-0.00215, 0.02074, 0.07581], atol=0.002)


def test_euroc_files_follow_the_issue_shape(euroc_result):
    _, out = euroc_result
    doc = yaml.safe_load((out / "calibration.yaml").read_text())
    assert set(doc["T_lidar_imu"]) == {"xyz", "q_xyzw"} and len(doc["T_lidar_imu"]["q_xyzw"]) == 4
    assert doc["time_offset_s"] == pytest.approx(SHIFT_S, abs=0.002)
    assert set(doc["sigma"]) == {"rotation_deg", "translation_m", "time_offset_s"}
    assert all(isinstance(v, float) for v in doc["sigma"]["rotation_deg"])  # a flying MAV excites every axis
    assert {"rotation", "translation", "time_offset"} <= set(doc["excitation"])
    assert (out / "alignment.png").stat().st_size > 10_000
    assert "<joint" in (out / "urdf_joint.xml").read_text()
    assert (out / "static_transform.txt").read_text().startswith("ros2 run tf2_ros static_transform_publisher --x ")


def test_ouster_capture_is_too_little_motion_said_clearly(shared_data, tmp_path):
    bag = require_file(shared_data / "ouster" / "OS-1-128_lb_n3_converted.bag")
    result = CliRunner().invoke(calibrate_app, [str(bag), "-o", str(tmp_path)])
    assert result.exit_code == 1
    assert result.output.strip() == (
        "orchard-calibrate: error: too little motion for anything: 3 scans over 0.2 s on /ouster/points (needs >= 20 poses "
        "and >= 20 deg of rotation); drive: turn it: turns in place both ways, figure-eights; pitch it: drive up and down a "
        "slope, over a kerb; roll it: drive across a side slope, put one side over a kerb")


def test_a_one_scan_capture_says_one_scan(shared_data, tmp_path):
    bag = require_file(shared_data / "ouster" / "OS-0-128-U1_converted.bag")
    result = CliRunner().invoke(calibrate_app, [str(bag), "-o", str(tmp_path)])
    assert result.exit_code == 1
    assert result.output.strip().startswith(
        "orchard-calibrate: error: too little motion for anything: 1 scan over 0.0 s on /ouster/points (needs >= 20 poses ")
