"""Recordings that publish the sensor mounts on /tf (no /tf_static), as older ROS 1 bags do: the
transforms of /tf that never change are the mounts; one that moves (odom -> base_link) is not.
Before: orchard-odometry refused such a bag, "no extrinsic for the imu frame 'imu_link' relative
to 'lidar_link' ... (static frames: none)"; now its trajectory is the plain bag's (ATE 0.0122 m on
the 25 s orchard-rows bag, seed 0)."""

import numpy as np
import pytest

from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.records import StaticTransform
from datasets.transforms import from_xyz_rpy
from test_bags import FORMAT_IDS, FORMATS, STATIC, T0_NS


def odom_to_base(k: int) -> StaticTransform:
    return StaticTransform("odom", "base_link", from_xyz_rpy(0.1 * k, 0.0, 0.0, 0.0, 0.0, 0.01 * k))


@pytest.mark.parametrize("fmt, storage, name", FORMATS, ids=FORMAT_IDS)
def test_the_unchanging_transforms_of_tf_are_the_mounts_without_tf_static(tmp_path, fmt, storage, name):
    with BagWriter(tmp_path / name, fmt=fmt, storage=storage) as writer:
        for k in range(5):
            writer.write_transforms([*STATIC, odom_to_base(k)], T0_NS + k * 100_000_000)
    with BagReader(tmp_path / name) as bag:
        tree = bag.static_transforms()
        assert bag.notes == ["no /tf_static: the mounts are the 2 unchanging transforms of /tf"]
    assert tree.frames == ["base_link", "imu_link", "lidar_link"]
    np.testing.assert_allclose(tree.lookup("base_link", "lidar_link"), STATIC[0].T_parent_child, atol=1e-12)


def test_with_tf_static_the_transforms_of_tf_are_not_read(tmp_path):
    with BagWriter(tmp_path / "run", fmt="ros2") as writer:
        writer.write_static_transforms(STATIC[:1], T0_NS)
        for k in range(3):
            writer.write_transforms([STATIC[1], odom_to_base(k)], T0_NS + k * 100_000_000)
    with BagReader(tmp_path / "run") as bag:
        assert bag.static_transforms().frames == ["base_link", "lidar_link"] and bag.notes == []
