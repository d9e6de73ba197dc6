"""orchard-odometry --calibration: T_lidar_imu and the IMU time offset of calibration.yaml win over
/tf_static, and the run names the file as the source."""

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from slam.errors import ExtrinsicsError
from slam.extrinsics import read_calibration


@pytest.fixture(scope="module")
def bag():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)


def _write(path, T, offset_s):
    q = Rotation.from_matrix(T[:3, :3]).as_quat()
    path.write_text(yaml.safe_dump({"T_lidar_imu": {"xyz": T[:3, 3].tolist(), "q_xyzw": q.tolist()}, "time_offset_s": offset_s}))
    return path


def _true_T_lidar_imu(folder):
    ext = yaml.safe_load((folder / "world.yaml").read_text())["extrinsics"]
    return np.linalg.inv(np.array(ext["T_base_lidar_link"])) @ np.array(ext["T_base_imu_link"])


def test_a_malformed_calibration_file_is_refused_by_name(tmp_path):
    (tmp_path / "c.yaml").write_text("T_lidar_imu: {xyz: [0, 0]}\n")
    with pytest.raises(ExtrinsicsError, match=r"c\.yaml: not a calibration file \(needs T_lidar_imu: \{xyz: \[3\], q_xyzw: \[4\]\} and time_offset_s\)$"):
        read_calibration(tmp_path / "c.yaml")
    (tmp_path / "d.yaml").write_text("T_lidar_imu: {xyz: [0, 0, 0], q_xyzw: [0, 0, 0, 2]}\ntime_offset_s: 0.0\n")
    with pytest.raises(ExtrinsicsError, match=r"d\.yaml: T_lidar_imu q_xyzw must be a unit quaternion and all values finite$"):
        read_calibration(tmp_path / "d.yaml")
    (tmp_path / "e.yaml").write_text("T_lidar_imu: {xyz: [0, 0, 0], q_xyzw: [0, 0, 0, 1]}\ntime_offset_s: .nan\n")
    with pytest.raises(ExtrinsicsError, match=r"e\.yaml: time_offset_s must be a finite number of seconds, got nan$"):
        read_calibration(tmp_path / "e.yaml")
    (tmp_path / "f.yaml").write_text("T_lidar_imu: {xyz: [0, .inf, 0], q_xyzw: [0, 0, 0, 1]}\ntime_offset_s: 0.0\n")
    with pytest.raises(ExtrinsicsError, match=r"f\.yaml: T_lidar_imu xyz must be three finite numbers \(m\), got \[0\.0, inf, 0\.0\]$"):
        read_calibration(tmp_path / "f.yaml")
    with pytest.raises(ExtrinsicsError, match=r"^calibration file not found: .*missing\.yaml$"):
        read_calibration(tmp_path / "missing.yaml")


def test_the_calibration_wins_over_tf_static_and_is_named_in_the_summary(bag, tmp_path):
    from slam.pipeline import run_odometry

    cal = _write(tmp_path / "calibration.yaml", _true_T_lidar_imu(bag), 0.0)
    summary = run_odometry(bag / "bag", None, ground_truth=bag / "ground_truth.tum", calibration=cal, end_s=12.0).summary
    assert summary["extrinsics_imu"] == f"calibration {cal}"
    assert summary["mode"] == "lio"
    assert summary["ate_rmse_m"] < 0.05  # 0.02-0.03 m with /tf_static on these bags


def test_the_imu_follows_the_lidar_extrinsic_unless_given_explicitly():
    from datasets.records import StaticTransform
    from datasets.tf import TfTree
    from datasets.transforms import from_xyz_rpy
    from slam.config import OdometryConfig
    from slam.extrinsics import SensorCalibration
    from slam.pipeline import _extrinsics

    class Reader:
        def static_transforms(self):
            return TfTree([StaticTransform("base_link", "lidar_link", from_xyz_rpy(0.3, 0, 1.0)),
                           StaticTransform("base_link", "imu_link", np.eye(4))])

    T_lidar_imu = from_xyz_rpy(-0.1, 0.05, -0.3, 0, 0, np.pi / 2)
    cal = SensorCalibration(T_lidar_imu, -0.012, "calibration c.yaml")
    base, lidar, imu = _extrinsics(Reader(), OdometryConfig(), "lidar_link", "imu_link", None, None, cal)
    assert imu.source == "calibration c.yaml"
    np.testing.assert_allclose(imu.T_base_sensor, from_xyz_rpy(0.3, 0, 1.0) @ T_lidar_imu, atol=1e-12)
    # an explicit --T-base-imu still wins
    _, _, explicit = _extrinsics(Reader(), OdometryConfig(), "lidar_link", "imu_link", None, "0,0,0,0,0,0,1", cal)
    assert explicit.source == "explicit"
