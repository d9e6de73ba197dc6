"""orchard-info on an IMU mounted upside down or on its side, with its mount on /tf_static: the
gravity line told the user to "pass the IMU rotation explicitly" although the bag's own
base_link -> imu_link already turns gravity onto the base's +z (what every command reads)."""

import numpy as np

from datasets.bag_writer import BagWriter
from datasets.info import describe
from datasets.records import ImuSample, StaticTransform
from datasets.transforms import from_xyz_rpy

T0_NS = 1_700_000_000_000_000_000


def imu_bag(path, accel, mounts):
    with BagWriter(path, fmt="ros2", storage="mcap") as writer:
        writer.write_static_transforms([StaticTransform("base_link", child, T) for child, T in mounts], T0_NS)
        for i in range(201):
            writer.write("/imu", ImuSample(T0_NS + i * 10_000_000, np.zeros(3), np.array(accel), "imu_link"))
    return path


def test_a_mount_on_tf_static_that_turns_gravity_up_is_named_instead_of_asking_for_a_rotation(tmp_path):
    upside_down = [("imu_link", from_xyz_rpy(0.0, 0.0, 0.3, np.pi, 0.0, 0.0))]
    imu = describe(imu_bag(tmp_path / "a", (0.0, 0.0, -9.81), upside_down))["topics"]["/imu"]
    assert imu["gravity"] == ("gravity on -z (9.81 m/s^2), not +z as REP-145 expects, but /tf_static's "
                              "base_link -> imu_link turns it onto the base's +z")
    on_its_side = [("imu_link", from_xyz_rpy(0.0, 0.0, 0.3, np.pi / 2, 0.0, 0.0))]
    imu = describe(imu_bag(tmp_path / "b", (0.0, 9.8, 0.0), on_its_side))["topics"]["/imu"]
    assert imu["gravity"].endswith("but /tf_static's base_link -> imu_link turns it onto the base's +z")


def test_a_mount_that_does_not_turn_gravity_up_still_asks_for_the_rotation(tmp_path):
    level = [("imu_link", from_xyz_rpy(0.0, 0.0, 0.3, 0.0, 0.0, 0.0))]
    imu = describe(imu_bag(tmp_path / "a", (0.0, 0.0, -9.81), level))["topics"]["/imu"]
    assert imu["gravity"] == "gravity on -z (9.81 m/s^2), not +z as REP-145 expects: pass the IMU rotation explicitly"
    imu = describe(imu_bag(tmp_path / "b", (0.0, 0.0, -9.81), []))["topics"]["/imu"]
    assert imu["gravity"].endswith("pass the IMU rotation explicitly")
