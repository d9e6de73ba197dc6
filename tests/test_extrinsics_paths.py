"""The odometry (`slam.pipeline`) and the map's grid pass (`slam.lidar_grid`) resolve the same
T_base_lidar and base frame from one bag: both go through `slam.extrinsics.resolve_lidar`."""

from dataclasses import replace

import numpy as np
import pytest

from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.errors import ConfigError
from datasets.records import LidarScan, StaticTransform
from datasets.transforms import from_xyz_quat_xyzw, from_xyz_rpy
from slam.config import OdometryConfig
from slam.lidar_grid import lidar_extrinsics
from slam.pipeline import _extrinsics

T0_NS = 1_700_000_000_000_000_000
T_BASE_LIDAR = from_xyz_rpy(0.25, -0.1, 1.15, 0.02, -0.03, 0.4)


def _bag(path, static: bool):
    with BagWriter(path, fmt="ros2") as writer:
        if static:
            writer.write_static_transforms([StaticTransform("base_link", "lidar_link", T_BASE_LIDAR)], T0_NS)
        points = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.5]])
        writer.write("/points", LidarScan(T0_NS + 1000, points, np.array([T0_NS + 1000, T0_NS + 2000]), "lidar_link"))
    return path


def _both(bag, config: OdometryConfig):
    """(base, T, source) from the odometry (LiDAR-only), and (T, source) from the grid pass given the odometry's
    base frame (a map from odometry) and the configured one (a map from given poses)."""
    with BagReader(bag) as reader:
        base, lidar, _ = _extrinsics(reader, config, "lidar_link", None, None, None)
    return (base, lidar.T_base_sensor, lidar.source), lidar_extrinsics(bag, "/points", base, config), \
        lidar_extrinsics(bag, "/points", config.base_frame, config)


@pytest.mark.parametrize("static", [False, True], ids=["no-tf_static", "tf_static"])
def test_odometry_and_grid_pass_give_the_same_T_base_lidar(tmp_path, static):
    bag = _bag(tmp_path / "run", static)
    (base, T, source), from_odometry_base, from_config_base = _both(bag, OdometryConfig())
    truth = T_BASE_LIDAR if static else np.eye(4)  # without /tf_static the LiDAR frame is the base
    assert base == ("base_link" if static else "lidar_link")
    assert source == ("/tf_static" if static else "identity (sensor is the base)")
    np.testing.assert_allclose(T, truth, atol=1e-9)
    for T_grid, source_grid in (from_odometry_base, from_config_base):
        assert source_grid == source
        np.testing.assert_array_equal(T_grid, T)


def test_a_configured_extrinsic_or_urdf_keeps_base_link_on_both_paths(tmp_path):
    bag = _bag(tmp_path / "run", static=False)
    configured = replace(OdometryConfig(), T_base_lidar="0.5,0,1.2,0,0,0.0499792,0.9987503")
    (base, T, source), *grid = _both(bag, configured)
    assert (base, source) == ("base_link", "config")
    np.testing.assert_allclose(T, from_xyz_quat_xyzw([0.5, 0, 1.2], [0, 0, 0.0499792, 0.9987503]), atol=1e-7)
    for T_grid, source_grid in grid:
        assert source_grid == "config"
        np.testing.assert_array_equal(T_grid, T)

    urdf = tmp_path / "robot.urdf"
    urdf.write_text('<robot name="r"><link name="base_link"/><link name="lidar_link"/>'
                    '<joint name="j" type="fixed"><parent link="base_link"/><child link="lidar_link"/>'
                    '<origin xyz="0.25 -0.1 1.15" rpy="0.02 -0.03 0.4"/></joint></robot>')
    (base, T, source), *grid = _both(bag, replace(OdometryConfig(), urdf=str(urdf)))
    assert (base, source) == ("base_link", f"urdf {urdf}")
    np.testing.assert_allclose(T, T_BASE_LIDAR, atol=1e-9)
    for T_grid, source_grid in grid:
        assert source_grid == source
        np.testing.assert_array_equal(T_grid, T)


def test_a_malformed_configured_extrinsic_is_the_same_error_on_both_paths(tmp_path):
    bag = _bag(tmp_path / "run", static=False)
    config = replace(OdometryConfig(), T_base_lidar="")
    message = r"T_base_lidar must be 'x,y,z,qx,qy,qz,qw', got ''"
    with BagReader(bag) as reader, pytest.raises(ConfigError, match=message):
        _extrinsics(reader, config, "lidar_link", None, None, None)
    with pytest.raises(ConfigError, match=message):
        lidar_extrinsics(bag, "/points", "base_link", config)
