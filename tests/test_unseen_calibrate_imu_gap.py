"""orchard-calibrate on a bag whose IMU has a 10 s gap in the middle (the 40 s calibration scenario,
seed 31, /imu removed from 15 to 25 s): before, the increments and windows across the gap were
fitted to a gyro and accelerometer interpolated over 10 s; every rotation, lever-arm and offset axis
came out 'unobservable', the prior was kept for all of them and the advice was to drive more, exit 0,
without a word about the gap. Now the gap is said and left out: 280 of the whole bag's 390 increments
and 258 of its 379 windows, errors against the truth -0.09 / 0.32 / -0.14 deg (sigma 0.09 / 0.09 /
0.32), lever arm 0.59 / 0.06 cm (sigma 0.9 / 1.1), offset 1.9 ms (sigma 2.7); the whole bag
-0.14 / 0.19 / -0.28 deg, -0.40 / -0.43 cm, 3.5 ms."""

import numpy as np
import pytest

from calibration.config import CalibrationConfig
from calibration.inputs import load
from calibration.rotation import HandEye
from calibration.streams import ImuStream, PoseStream
from calibration.translation import LeverArmWindows
from datasets.bag_writer import BagWriter
from test_calibration_inputs import _imu, _scan

GAP = (4.0, 6.0)


def turning(t_s, rate_radps=0.5):
    """Poses turning about z at a constant rate: rotations (N, 3, 3)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.outer(rate_radps * t_s, [0.0, 0.0, 1.0])).as_matrix()


def streams():
    t_imu = np.arange(0.0, 10.0, 0.01)
    t_imu = t_imu[(t_imu < GAP[0]) | (t_imu > GAP[1])]
    imu = ImuStream(t_imu, np.tile([0.0, 0.0, 0.5], (len(t_imu), 1)), np.tile([0.0, 0.0, 9.81], (len(t_imu), 1)))
    t = np.arange(0.0, 10.0, 0.1)
    return imu, PoseStream(t, turning(t), np.zeros((len(t), 3)))


def straddles(t0, t1):
    return (t0 < GAP[1]) & (t1 > GAP[0])


def test_the_imu_names_its_gap_and_covers_no_interval_across_it():
    imu, _ = streams()
    starts, ends = imu.gaps()
    np.testing.assert_allclose(np.c_[starts, ends], [[3.99, 6.01]], atol=1e-9)
    assert imu.covers(np.array([1.0, 3.9, 5.0, 6.05, 9.0]), np.array([2.0, 4.5, 7.0, 7.0, 10.5])).tolist() == [
        True, False, False, True, False]


def test_increments_and_windows_across_an_imu_gap_are_left_out():
    imu, poses = streams()
    hand_eye = HandEye(poses, imu, 2.0, 0.05, span_s=0.5)
    assert not straddles(hand_eye.t0 - 0.05, hand_eye.t1 + 0.05).any()
    assert len(hand_eye.t0) == 95 - 27          # of 95: the 26 within 0.05 s of the gap or across it, and the first
    windows = LeverArmWindows(poses, imu, np.zeros(3), 0.0, 0.3, 2.0)
    t = poses.t_s
    assert not straddles(t[windows.centres - windows.n], t[windows.centres + windows.n]).any()
    np.testing.assert_allclose(hand_eye.imu_increments(np.zeros(3), 0.0), hand_eye.poses_dR, atol=1e-9)


def test_a_bag_whose_imu_has_a_gap_says_so(tmp_path):
    bag = tmp_path / "b"
    with BagWriter(bag, fmt="ros2") as writer:
        records = [("/points", _scan(10**18 + int(t * 1e9))) for t in np.arange(0.0, 4.0, 0.1)]
        records += [("/imu", _imu(10**18 + int(t * 1e9))) for t in np.arange(0.0, 4.0, 0.01) if not 1.5 < t < 2.5]
        for topic, rec in sorted(records, key=lambda r: r[1].stamp_ns):
            writer.write(topic, rec)
    with pytest.warns(UserWarning) as caught:
        load(bag, CalibrationConfig(odometry_processes=1))
    assert [str(w.message) for w in caught if "gap" in str(w.message)] == [
        "the IMU on /imu has 1 gap without samples (1.00 s the longest, 1.5-2.5 s after its first sample): "
        "the poses across it are left out"]
