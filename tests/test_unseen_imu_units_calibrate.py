"""orchard-calibrate on an IMU whose accelerations are in g instead of m/s^2. Before, the run
ended with exit 0 and a lever arm 0.12 m off along x (-0.234 against -0.113 m from the same bag in
m/s^2; 15 s calibration scenario, seed 0) without a word. Now the IMU is refused in one line, as
orchard-odometry refuses it."""

import dataclasses

import numpy as np
import pytest

from calibration.config import CalibrationConfig
from calibration.errors import ImuUnitsError
from calibration.inputs import load
from tests.test_unseen_calibrate_stamps import bag_and_poses


def test_an_imu_in_g_is_refused_by_name(tmp_path):
    from datasets.bag_writer import BagWriter
    from datasets.bags import BagReader

    bag, tum = bag_and_poses(tmp_path / "m", 0)
    with BagReader(bag) as source, BagWriter(tmp_path / "g") as out:
        out.write_static_transforms(list(source.static_transforms().transforms), source.start_ns)
        for topic, record in source.records(["/imu"]):
            out.write(topic, dataclasses.replace(record, accel=record.accel / 9.80665))
    with pytest.raises(ImuUnitsError) as err:
        load(tmp_path / "g", CalibrationConfig(), trajectory=tum)
    assert str(err.value) == ("the IMU on /imu reads a mean specific force of 1.00 m/s^2, not about 9.81: "
                              "accelerations in g or another unit instead of m/s^2?")


def test_an_imu_in_m_per_s2_is_read(tmp_path):
    bag, tum = bag_and_poses(tmp_path, 0)
    assert np.linalg.norm(load(bag, CalibrationConfig(), trajectory=tum).imu.accel_mps2.mean(axis=0)) == pytest.approx(9.81)


def test_a_gyro_in_degrees_per_second_is_refused_by_name(tmp_path):
    from calibration.estimate import estimate

    bag, tum = bag_and_poses(tmp_path, 0)
    inputs = load(bag, CalibrationConfig(), trajectory=tum)
    in_deg = dataclasses.replace(inputs.imu, gyro_radps=np.degrees(inputs.imu.gyro_radps))
    with pytest.raises(ImuUnitsError) as err:
        estimate(inputs.poses, in_deg, inputs.prior.T_lidar_imu, CalibrationConfig())
    assert str(err.value) == ("the gyro turns 57.3 times as fast as the poses (mean rate 28.65 against 0.50 rad/s): "
                              "rates in deg/s instead of rad/s?")


def test_a_gyro_in_radians_per_second_turns_as_the_poses(tmp_path):
    from calibration.time_offset import gyro_scale

    bag, tum = bag_and_poses(tmp_path, 0)
    inputs = load(bag, CalibrationConfig(), trajectory=tum)
    assert gyro_scale(inputs.poses, inputs.imu, 0.0)[0] == pytest.approx(1.0, abs=0.02)
