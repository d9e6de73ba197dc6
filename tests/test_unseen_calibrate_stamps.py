"""orchard-calibrate on a bag whose IMU header stamps go back now and then (every 50th sample
stamped 15-20 ms early, before the one logged ahead of it, as a driver's clock jitter gives). Before, the reader
dropped those samples (and stamped any header stamp 0 with the log time) without a word, where
orchard-odometry says so; on the 15 s calibration scenario the coarse time offset moved from 2.0 to
2.5 ms and the run said nothing. Now the calibration warns with the reader's count, as orchard-odometry does."""

import numpy as np
import pytest

from calibration.config import CalibrationConfig
from calibration.inputs import load
from datasets.bag_writer import BagWriter
from datasets.records import ImuSample, StaticTransform, Trajectory
from datasets.trajectory_io import write_tum
from datasets.transforms import from_xyz_rpy

T0 = 1_700_000_000_000_000_000


def bag_and_poses(tmp_path, back_every: int):
    """10 s of 100 Hz IMU turning about z, every `back_every`-th sample stamped 15 ms early; poses at 10 Hz."""
    bag = tmp_path / "bag"
    with BagWriter(bag, fmt="ros2") as writer:
        writer.write_static_transforms([StaticTransform("lidar_link", "imu_link", from_xyz_rpy(-0.1, 0, -0.3, 0, 0, 1.0))], T0)
        for k, t in enumerate(np.arange(0.0, 10.0, 0.01)):
            log_ns = T0 + int(round(t * 1e9))
            stamp_ns = log_ns - (15_000_000 if back_every and k % back_every == back_every - 1 else 0)
            writer.write("/imu", ImuSample(stamp_ns, np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 9.81]), "imu_link"), log_ns)
    stamps = T0 + (np.arange(0.0, 10.0, 0.1) * 1e9).astype(np.int64)
    poses = np.stack([from_xyz_rpy(0, 0, 0, 0, 0, 0.05 * k) for k in range(len(stamps))])
    tum = tmp_path / "poses.tum"
    write_tum(tum, Trajectory(stamps, poses, "map", "lidar_link"))
    return bag, tum


def test_imu_samples_stamped_before_the_previous_one_are_said_to_be_dropped(tmp_path):
    bag, tum = bag_and_poses(tmp_path, 50)
    with pytest.warns(UserWarning) as caught:
        inputs = load(bag, CalibrationConfig(), trajectory=tum)
    assert [str(w.message) for w in caught] == [
        "20 messages on /imu dropped: 0 with the previous one's header stamp, 20 stamped before it"]
    assert len(inputs.imu.t_s) == 1000 - 20 and (np.diff(inputs.imu.t_s) > 0).all()


def test_an_imu_in_order_gives_no_word(tmp_path, recwarn):
    bag, tum = bag_and_poses(tmp_path, 0)
    inputs = load(bag, CalibrationConfig(), trajectory=tum)
    assert len(inputs.imu.t_s) == 1000 and [str(w.message) for w in recwarn] == []
