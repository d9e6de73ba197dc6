"""Real data: EuRoC V1_02's IMU against its Vicon trajectory turned and shifted by known amounts;
the Ouster OS-1 capture, whose 0.3 s cannot determine anything and says so."""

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
