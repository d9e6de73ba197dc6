"""orchard-odometry --calibration FILE checked the LiDAR frame the file names (`frames: lidar`)
against the bag, but not its IMU frame: a calibration.yaml whose `frames: imu` names another IMU
than the bag's (another robot's file) was applied without a word. Now it is refused in one line
naming both frames, exit 1; a file naming the bag's IMU (or one namespaced like it, or none) is
taken as before."""

import subprocess
import sys

import numpy as np
import pytest
import yaml

from test_unseen_calibration_frame import T_BASE_LIDAR, T_CAL, calibration, imu_mount

from slam.errors import ExtrinsicsError


def test_a_calibration_of_another_imu_frame_is_refused_naming_both(tmp_path):
    cal = calibration(tmp_path, {"lidar": "lidar_link", "imu": "other_robot/imu_0"})
    with pytest.raises(ExtrinsicsError) as caught:
        imu_mount(cal)
    assert str(caught.value) == (f"calibration {tmp_path / 'calibration.yaml'} calibrates the IMU frame "
                                 "'other_robot/imu_0', but this bag's IMU is 'imu_link': a calibration of another "
                                 "sensor setup?")


@pytest.mark.parametrize("imu", ["imu_link", "robot1/imu_link"])
def test_a_calibration_of_the_bags_imu_is_taken(tmp_path, imu):
    imu_ext = imu_mount(calibration(tmp_path, {"lidar": "lidar_link", "imu": imu}))
    np.testing.assert_allclose(imu_ext.T_base_sensor, T_BASE_LIDAR @ T_CAL, atol=1e-12)


def test_orchard_odometry_refuses_it_in_one_line(tmp_path):
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", 20.0, 0)
    doc = {"T_lidar_imu": {"xyz": [0.0, 0.0, 0.0], "q_xyzw": [0.0, 0.0, 0.0, 1.0]}, "time_offset_s": 0.0,
           "frames": {"lidar": "lidar_link", "imu": "imu_other"}}
    path = tmp_path / "calibration.yaml"
    path.write_text(yaml.safe_dump(doc))
    done = subprocess.run([sys.executable, "-c", "from slam.cli import odometry_main; odometry_main()", str(run / "bag"),
                           "--calibration", str(path), "-o", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 1 and not (tmp_path / "out" / "trajectory.tum").exists()
    assert done.stderr.strip().splitlines() == [
        f"orchard-odometry: error: calibration {path} calibrates the IMU frame 'imu_other', but this bag's IMU is "
        "'imu_link': a calibration of another sensor setup?"]
