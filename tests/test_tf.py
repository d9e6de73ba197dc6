"""The static TF tree: lookups along chains and across branches, errors, and the Ouster factory TF."""

import json

import numpy as np
import pytest

from conftest import require_file
from datasets.bags import BagReader
from datasets.errors import DatasetError
from datasets.records import StaticTransform
from datasets.tf import TfTree
from datasets.transforms import from_xyz_rpy, invert

T_BASE_LIDAR = from_xyz_rpy(0.3, 0.0, 0.8, 0.0, 0.1, 0.0)
T_BASE_IMU = from_xyz_rpy(0.1, -0.05, 0.2, np.pi, 0.0, 0.2)
T_LIDAR_CAMERA = from_xyz_rpy(0.05, 0.0, -0.1, -np.pi / 2, 0.0, -np.pi / 2)


def tree():
    return TfTree([
        StaticTransform("base_link", "lidar", T_BASE_LIDAR),
        StaticTransform("base_link", "imu", T_BASE_IMU),
        StaticTransform("lidar", "camera", T_LIDAR_CAMERA),
        StaticTransform("odom_other", "marker", np.eye(4)),
    ])


def test_lookup_follows_a_chain_down_the_tree():
    np.testing.assert_allclose(tree().lookup("base_link", "camera"), T_BASE_LIDAR @ T_LIDAR_CAMERA, atol=1e-12)


def test_lookup_across_branches_goes_through_the_common_parent():
    expected = invert(T_BASE_IMU) @ T_BASE_LIDAR @ T_LIDAR_CAMERA
    np.testing.assert_allclose(tree().lookup("imu", "camera"), expected, atol=1e-12)


def test_opposite_lookups_are_inverses_and_a_frame_maps_to_itself():
    t = tree()
    np.testing.assert_allclose(t.lookup("camera", "imu") @ t.lookup("imu", "camera"), np.eye(4), atol=1e-12)
    np.testing.assert_array_equal(t.lookup("imu", "imu"), np.eye(4))


def test_lookup_maps_points_from_source_into_target():
    point_in_lidar = np.array([1.0, 2.0, 3.0, 1.0])
    point_in_base = tree().lookup("base_link", "lidar") @ point_in_lidar
    np.testing.assert_allclose(point_in_base[:3], T_BASE_LIDAR[:3, :3] @ point_in_lidar[:3] + T_BASE_LIDAR[:3, 3])


def test_frames_and_membership():
    t = tree()
    assert t.frames == ["base_link", "camera", "imu", "lidar", "marker", "odom_other"]
    assert t.has("camera") and not t.has("map")
    assert len(t) == 4


def test_a_later_edge_replaces_an_earlier_one_even_when_reversed():
    t = TfTree([StaticTransform("a", "b", from_xyz_rpy(1.0)), StaticTransform("b", "a", from_xyz_rpy(5.0))])
    assert len(t) == 1
    np.testing.assert_allclose(t.lookup("a", "b")[:3, 3], [-5.0, 0.0, 0.0])


def test_unknown_frame_is_named_with_the_known_ones():
    with pytest.raises(DatasetError, match=r"no transform from 'imu' to 'map': frame 'map' is not in the static TF tree \(frames: base_link, camera"):
        tree().lookup("map", "imu")


def test_disconnected_frames_are_reported():
    with pytest.raises(DatasetError, match=r"no transform from 'marker' to 'imu': the frames are in disconnected TF trees"):
        tree().lookup("imu", "marker")


def _ouster_matrix(values) -> np.ndarray:
    """Ouster metadata 4x4 row-major, translation in millimetres -> metres."""
    T = np.array(values, dtype=np.float64).reshape(4, 4)
    T[:3, 3] /= 1000.0
    return T


@pytest.mark.parametrize("bag_name, metadata_name", [
    ("OS-1-128_lb_n3_converted.bag", "OS-1-128_v2.3.0_1024x10.json"),
    ("OS-0-128-U1_converted.bag", "OS-0-128-U1_v2.3.0_1024x10.json"),
])
def test_ouster_tf_static_gives_the_factory_lidar_imu_transform(shared_data, bag_name, metadata_name):
    bag_path = require_file(shared_data / "ouster" / bag_name)
    metadata = json.loads(require_file(shared_data / "ouster" / metadata_name).read_text())
    # The metadata maps the IMU and LiDAR frames into the sensor (housing) frame os_sensor.
    T_sensor_imu = _ouster_matrix(metadata["imu_to_sensor_transform"])
    T_sensor_lidar = _ouster_matrix(metadata["lidar_to_sensor_transform"])
    with BagReader(bag_path) as bag:
        tf = bag.static_transforms()
    assert tf.frames == ["os_imu", "os_lidar", "os_sensor"]
    np.testing.assert_allclose(tf.lookup("os_sensor", "os_imu"), T_sensor_imu, atol=1e-9)
    np.testing.assert_allclose(tf.lookup("os_sensor", "os_lidar"), T_sensor_lidar, atol=1e-9)
    np.testing.assert_allclose(tf.lookup("os_lidar", "os_imu"), invert(T_sensor_lidar) @ T_sensor_imu, atol=1e-9)
