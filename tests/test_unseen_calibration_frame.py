"""orchard-odometry --calibration FILE written by orchard-calibrate against given poses of base_link
(`--trajectory ground_truth.tum`): T_lidar_imu there is the IMU's pose in base_link, and the file says
so (`frames: lidar: base_link`). Before, the odometry read every calibration as the IMU's pose in
the LiDAR frame and composed it with the LiDAR's mount: the IMU sat off by that mount (on the
simulated robot 1.2 m up and 0.25 m forward) without a word. Now the file's frame is taken: the
LiDAR's own composes as before, the base frame's is T_base_imu itself, another frame is refused."""

import numpy as np
import pytest
import yaml

from datasets.records import StaticTransform
from datasets.tf import TfTree
from datasets.transforms import from_xyz_rpy
from slam.config import OdometryConfig
from slam.errors import ExtrinsicsError
from slam.extrinsics import read_calibration
from slam.pipeline import _extrinsics

T_BASE_LIDAR = from_xyz_rpy(0.25, 0, 1.2)
T_CAL = from_xyz_rpy(-0.1, 0.05, -0.3, 0, 0, np.pi / 2)


class Reader:
    def static_transforms(self):
        return TfTree([StaticTransform("base_link", "lidar_link", T_BASE_LIDAR),
                       StaticTransform("base_link", "imu_link", np.eye(4))])


def calibration(tmp_path, frames):
    doc = {"T_lidar_imu": {"xyz": T_CAL[:3, 3].tolist(), "q_xyzw": [0.0, 0.0, 2 ** -0.5, 2 ** -0.5]},
           "time_offset_s": 0.0}
    if frames is not None:
        doc["frames"] = frames
    path = tmp_path / "calibration.yaml"
    path.write_text(yaml.safe_dump(doc))
    return read_calibration(path)


def imu_mount(cal):
    return _extrinsics(Reader(), OdometryConfig(), "lidar_link", "imu_link", None, None, cal)[2]


def test_a_calibration_against_base_link_poses_is_the_imus_mount_itself(tmp_path):
    imu = imu_mount(calibration(tmp_path, {"lidar": "base_link", "imu": "imu_link", "base": "base_link"}))
    np.testing.assert_allclose(imu.T_base_sensor, T_CAL, atol=1e-12)


@pytest.mark.parametrize("frames", [None, {"lidar": "lidar_link", "imu": "imu_link"}])
def test_a_calibration_in_the_lidar_frame_or_without_frames_composes_with_the_lidars_mount(tmp_path, frames):
    imu = imu_mount(calibration(tmp_path, frames))
    np.testing.assert_allclose(imu.T_base_sensor, T_BASE_LIDAR @ T_CAL, atol=1e-12)


def test_a_calibration_of_another_lidar_frame_is_refused(tmp_path):
    cal = calibration(tmp_path, {"lidar": "velodyne", "imu": "imu_link"})
    with pytest.raises(ExtrinsicsError) as caught:
        imu_mount(cal)
    assert str(caught.value) == (f"calibration {tmp_path / 'calibration.yaml'} gives the IMU's pose in 'velodyne', "
                                 "but this bag's LiDAR is 'lidar_link' on 'base_link': a calibration of another sensor setup?")
