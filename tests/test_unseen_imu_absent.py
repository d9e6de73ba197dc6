"""An IMU message whose angular velocity or linear acceleration is marked not present
(sensor_msgs/Imu: the covariance's first element -1), as an orientation-only AHRS or an
accelerometer-only board publishes them. Before, the zeros standing in for the missing vector were
taken as readings: orchard-odometry on a 20 s orchard bag with both missing ended in 'internal
error (LinAlgError: SVD did not converge)', with only the gyro missing it integrated a rate of 0,
and orchard-info stopped at 'IMU accelerations average to zero: cannot tell where gravity is'.
Now the reader refuses such a sample in one line naming the vector, and orchard-info says it."""

import numpy as np
import pytest

from datasets import bag_writer, record_messages
from datasets.bags import BagReader
from datasets.errors import DatasetError
from datasets.info import describe
from datasets.records import ImuSample, LidarScan

T0_NS = 1_700_000_000_000_000_000
ABSENT = {"gyro": ["angular_velocity_covariance"], "accel": ["linear_acceleration_covariance"],
          "both": ["angular_velocity_covariance", "linear_acceleration_covariance"]}
FIRST_MISSING = {"gyro": "angular velocity", "accel": "linear acceleration", "both": "angular velocity"}


def write_bag(path, fmt, absent, monkeypatch):
    """1 s of IMU at 100 Hz (at rest, +z up) and LiDAR at 10 Hz; `absent` names the IMU vectors
    whose covariance[0] is -1."""
    plain = record_messages.RecordMessages.imu

    def marked(self, rec):
        message = plain(self, rec)
        for name in ABSENT[absent] if absent else []:
            setattr(message, name, np.array([-1.0] + [0.0] * 8))
        return message

    monkeypatch.setattr(record_messages.RecordMessages, "imu", marked)
    rng = np.random.default_rng(0)
    with bag_writer.BagWriter(path, fmt=fmt, storage="sqlite3") as writer:
        if writer._encoders:  # ROS 2: IMU samples through the message path above, not the direct encoder
            writer._encoders = {kind: encode for kind, encode in writer._encoders.items() if kind is not ImuSample}
        for i in range(101):
            writer.write("/imu", ImuSample(T0_NS + i * 10_000_000, np.zeros(3), (0.0, 0.0, 9.81), "imu_link"))
        for i in range(11):
            stamp = T0_NS + i * 100_000_000
            writer.write("/points", LidarScan(stamp, rng.uniform(-10, 10, (50, 3)), np.full(50, stamp), "lidar", True))
    return path


@pytest.mark.parametrize("fmt", ["ros1", "ros2"])
@pytest.mark.parametrize("absent", ["gyro", "accel", "both"])
def test_an_imu_sample_without_a_vector_is_refused_naming_it(tmp_path, monkeypatch, fmt, absent):
    path = write_bag(tmp_path / ("run.bag" if fmt == "ros1" else "run"), fmt, absent, monkeypatch)
    what = FIRST_MISSING[absent]
    with BagReader(path) as bag, pytest.raises(DatasetError) as refused:
        list(bag.records(["/imu"]))
    assert str(refused.value) == (
        f"{path}: /imu at 0.000 s: the IMU message has no {what} ({what.replace(' ', '_')}_covariance[0] = -1: "
        f"not present); a 6-axis IMU is needed (the odometry runs LiDAR-only with use_imu: false)")


@pytest.mark.parametrize("fmt", ["ros1", "ros2"])
def test_a_whole_imu_sample_reads_as_before(tmp_path, monkeypatch, fmt):
    path = write_bag(tmp_path / ("run.bag" if fmt == "ros1" else "run"), fmt, None, monkeypatch)
    with BagReader(path) as bag:
        samples = [record for _, record in bag.records(["/imu"])]
    assert len(samples) == 101
    np.testing.assert_array_equal(samples[-1].accel, [0.0, 0.0, 9.81])


def test_orchard_info_says_the_vector_is_missing_and_describes_the_rest(tmp_path, monkeypatch):
    report = describe(write_bag(tmp_path / "run.bag", "ros1", "both", monkeypatch))
    imu = report["topics"]["/imu"]
    assert imu["gravity"] == ("the IMU message has no angular velocity (angular_velocity_covariance[0] = -1: not "
                              "present); a 6-axis IMU is needed (the odometry runs LiDAR-only with use_imu: false)")
    assert (imu["count"], imu["samples"]) == (101, 101)
    assert report["topics"]["/points"]["count"] == 11
