"""A /tf_static that mounts a sensor twice in different ways (republished after a calibration, or two
publishers of one frame) is read as tf2 reads it, the last mount winning, and orchard-info says so.

Before, the bag's description listed the last mount alone: a LiDAR moved 0.5 m up by a second
/tf_static message came out as 'base_link -> lidar_link translation 0.25 0 1.65' with no word of
the 1.15 m it was first given. orchard-odometry uses the last mount, as before (ATE 14.1 -> 15.7 mm
on the 8 s orchard-rows bag so raised), and names /tf_static as its source.
"""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.records import StaticTransform
from datasets.transforms import from_xyz_rpy
from test_bags import FORMAT_IDS, FORMATS, STATIC, T0_NS

RAISED = StaticTransform("base_link", "lidar_link", from_xyz_rpy(0.3, 0.0, 1.3, 0.0, 0.0, 0.0))
NOTE = ("/tf_static mounts lidar_link 2 ways, the last is used (base_link -> lidar_link translation 0.3 0 1.3, "
        "quaternion 0 0 0 1; the first: base_link -> lidar_link translation 0.3 0 0.8, quaternion 0 0.0249974 0 0.999688)")


def _bag(path, fmt, storage, second):
    with BagWriter(path, fmt=fmt, storage=storage) as writer:
        writer.write_static_transforms(STATIC, T0_NS)
        writer.write_static_transforms(second, T0_NS + 1_000_000)
    return path


@pytest.mark.parametrize("fmt, storage, name", FORMATS, ids=FORMAT_IDS)
def test_a_sensor_mounted_twice_keeps_the_last_mount_and_says_so(tmp_path, fmt, storage, name):
    with BagReader(_bag(tmp_path / name, fmt, storage, [RAISED])) as bag:
        tree = bag.static_transforms()
        assert bag.notes == [NOTE]
    np.testing.assert_allclose(tree.lookup("base_link", "lidar_link"), RAISED.T_parent_child, atol=1e-12)


def test_a_sensor_moved_under_another_parent_is_named_with_both_parents(tmp_path):
    under_imu = StaticTransform("imu_link", "lidar_link", from_xyz_rpy(0.2, 0.05, 0.6, np.pi, 0.05, 0.0))
    with BagReader(_bag(tmp_path / "run", "ros2", "sqlite3", [under_imu])) as bag:
        bag.static_transforms()
        assert len(bag.notes) == 1 and bag.notes[0].startswith(
            "/tf_static mounts lidar_link 2 ways, the last is used (imu_link -> lidar_link translation 0.2 0.05 0.6, ")
        assert "; the first: base_link -> lidar_link translation 0.3 0 0.8, " in bag.notes[0]


def test_the_same_mounts_published_twice_say_nothing(tmp_path):
    with BagReader(_bag(tmp_path / "run", "ros2", "sqlite3", STATIC)) as bag:
        assert len(bag.static_transforms().frames) == 3 and bag.notes == []


def test_orchard_info_prints_the_note_and_gives_it_in_json(tmp_path):
    from datasets.cli import info_app

    bag = _bag(tmp_path / "run", "ros2", "mcap", [RAISED])
    text = CliRunner().invoke(info_app, [str(bag)], env={"COLUMNS": "400"})
    assert text.exit_code == 0 and f"note: {NOTE}" in text.output.splitlines()
    report = json.loads(CliRunner().invoke(info_app, [str(bag), "--json"]).output)
    assert report["notes"] == [NOTE]
