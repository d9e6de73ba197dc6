"""Extrinsics: explicit values win over the config, the config over /tf_static, /tf_static over a URDF."""

import numpy as np
import pytest

from datasets.errors import ConfigError
from datasets.records import StaticTransform
from datasets.tf import TfTree
from datasets.transforms import from_xyz_quat_xyzw, from_xyz_rpy
from slam.errors import ExtrinsicsError
from slam.extrinsics import resolve, urdf_tree

URDF = """<robot name="orchard">
  <link name="base_link"/><link name="lidar_link"/><link name="imu_link"/>
  <joint name="lidar_joint" type="fixed"><parent link="base_link"/><child link="lidar_link"/>
    <origin xyz="0.25 0 1.15" rpy="0 0 0"/></joint>
  <joint name="imu_joint" type="fixed"><parent link="base_link"/><child link="imu_link"/>
    <origin xyz="0.13 0.05 0.8" rpy="0 0 1.5707963"/></joint>
  <joint name="wheel" type="continuous"><parent link="base_link"/><child link="wheel_link"/></joint>
</robot>"""

TF = TfTree([StaticTransform("base_link", "lidar_link", from_xyz_rpy(0.3, 0, 1.0))])


def test_an_explicit_extrinsic_wins_and_says_so():
    ext = resolve("lidar", "lidar_link", "base_link", "1,2,3,0,0,0,1", "0,0,0,0,0,0,1", TF, None)
    assert ext.source == "explicit"
    np.testing.assert_allclose(ext.T_base_sensor, from_xyz_quat_xyzw([1, 2, 3], [0, 0, 0, 1]))


def test_the_config_wins_over_tf_static():
    ext = resolve("lidar", "lidar_link", "base_link", None, "0.5,0,1,0,0,0,1", TF, None)
    assert ext.source == "config" and ext.T_base_sensor[0, 3] == pytest.approx(0.5)


def test_tf_static_wins_over_a_urdf(tmp_path):
    (tmp_path / "robot.urdf").write_text(URDF)
    ext = resolve("lidar", "lidar_link", "base_link", None, None, TF, str(tmp_path / "robot.urdf"))
    assert ext.source == "/tf_static" and ext.T_base_sensor[0, 3] == pytest.approx(0.3)


def test_a_urdf_gives_the_fixed_joints_when_tf_static_lacks_the_frame(tmp_path):
    (tmp_path / "robot.urdf").write_text(URDF)
    ext = resolve("imu", "imu_link", "base_link", None, None, TF, str(tmp_path / "robot.urdf"))
    assert ext.source == f"urdf {tmp_path / 'robot.urdf'}"
    np.testing.assert_allclose(ext.T_base_sensor, from_xyz_rpy(0.13, 0.05, 0.8, 0, 0, 1.5707963), atol=1e-12)
    assert not urdf_tree(tmp_path / "robot.urdf").has("wheel_link")  # moving joints are not extrinsics


def test_a_missing_extrinsic_names_the_frame_and_the_ways_to_give_it():
    with pytest.raises(ExtrinsicsError, match=r"no extrinsic for the imu frame 'imu_link' relative to 'base_link': "
                                              r"give --T-base-imu, set it in the config, or provide /tf_static or a "
                                              r"URDF \(static frames: base_link, lidar_link\)"):
        resolve("imu", "imu_link", "base_link", None, None, TF, None)


def test_a_malformed_explicit_extrinsic_is_rejected_by_name():
    with pytest.raises(ConfigError, match=r"T_base_lidar must be 'x,y,z,qx,qy,qz,qw', got '1,2,3'"):
        resolve("lidar", "lidar_link", "base_link", "1,2,3", None, TF, None)


def test_a_broken_urdf_is_an_error_naming_the_file(tmp_path):
    (tmp_path / "bad.urdf").write_text("<robot><joint")
    with pytest.raises(ExtrinsicsError, match=r"URDF .*bad.urdf is not valid XML"):
        urdf_tree(tmp_path / "bad.urdf")
