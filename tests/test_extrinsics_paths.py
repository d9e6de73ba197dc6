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


# --- a planar laser: orchard-map's LaserScan path takes its T_base_laser by the same rule ----------
T_BASE_LASER = from_xyz_rpy(0.4, 0.1, 0.3, 0.0, 0.0, np.pi / 2)   # forward, left, turned to the left


def _room_scan(T_world_laser, stamp_ns):
    """360 beams from the laser's pose inside the square room [-3, 7] x [-3, 3] (walls only)."""
    import math

    from datasets.records import LaserScan2D

    x, y = T_world_laser[0, 3], T_world_laser[1, 3]
    angles = np.arctan2(T_world_laser[1, 0], T_world_laser[0, 0]) + np.radians(np.arange(-180.0, 180.0, 1.0))
    c, s = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, (7.0 - x) / c, np.where(c < 0, (-3.0 - x) / c, np.inf))
        ty = np.where(s > 0, (3.0 - y) / s, np.where(s < 0, (-3.0 - y) / s, np.inf))
    return LaserScan2D(stamp_ns, -math.pi, math.radians(1.0), np.minimum(tx, ty), 0.05, 30.0, frame="laser")


def _laser_bag(path, static):
    """Wheel odometry of base_link along x and the scans of a laser mounted at T_BASE_LASER; /tf_static
    holds that mount (`static` "laser"), only another sensor's ("other") or nothing (None)."""
    from datasets.records import WheelOdometry
    from datasets.transforms import se2

    with BagWriter(path, fmt="ros2") as writer:
        if static is not None:
            child = "laser" if static == "laser" else "imu_link"
            writer.write_static_transforms([StaticTransform("base_link", child, T_BASE_LASER)], 0)
        for k in range(30):
            stamp = 1_000_000_000 + k * 100_000_000
            T_odom_base = se2(0.1 * k, 0.0, 0.0)
            writer.write("/odom", WheelOdometry(stamp, T_odom_base))
            writer.write("/scan", _room_scan(T_odom_base @ T_BASE_LASER, stamp + 1_000_000))
    return path


def _walls_found(grid):
    """How many of the room's wall points have an occupied cell within one cell."""
    walls = np.array([[7.0, 0.0], [7.0, 2.0], [-3.0, 1.0], [-3.0, -2.0], [2.0, 3.0], [4.0, 3.0], [2.0, -3.0]])
    found = 0
    for xy in walls:
        r, c = grid.world_to_grid(xy)
        found += bool((grid.data[r - 1:r + 2, c - 1:c + 2] == 100).any())
    return found, len(walls)


def test_a_laser_scan_bag_takes_its_laser_mount_from_tf_static(tmp_path):
    from datasets.map_io import load_map
    from slam.map_pipeline import MapPipelineConfig, build_map

    summary = build_map(_laser_bag(tmp_path / "bag", "laser"), tmp_path / "out", MapPipelineConfig(laser_slam=False))
    assert summary["extrinsics_scan"] == "/tf_static"
    found, walls = _walls_found(load_map(tmp_path / "out" / "map_clean.yaml"))
    assert found == walls


def test_without_tf_static_the_laser_is_the_base_as_for_a_lidar(tmp_path):
    from datasets.map_io import load_map
    from slam.map_pipeline import MapPipelineConfig, build_map

    # The odometry is then taken as the laser's own: the walls come out turned by the mount's 90 deg.
    summary = build_map(_laser_bag(tmp_path / "bag", None), tmp_path / "out", MapPipelineConfig(laser_slam=False))
    assert summary["extrinsics_scan"] == "identity (sensor is the base)"
    found, walls = _walls_found(load_map(tmp_path / "out" / "map_clean.yaml"))
    assert found < walls - 2


def test_a_base_frame_on_tf_static_without_the_laser_frame_is_an_error_naming_both(tmp_path):
    from slam.errors import ExtrinsicsError
    from slam.map_pipeline import MapPipelineConfig, build_map

    with pytest.raises(ExtrinsicsError, match=r"^no extrinsic for the laser frame 'laser' relative to 'base_link': "
                                              r"provide /tf_static or a URDF \(static frames: "):
        build_map(_laser_bag(tmp_path / "bag", "other"), tmp_path / "out", MapPipelineConfig(laser_slam=False))
