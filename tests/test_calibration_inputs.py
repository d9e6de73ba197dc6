"""orchard-calibrate's bad inputs: one line naming the problem, exit status 1, never a traceback."""

import numpy as np
import pytest
from typer.testing import CliRunner

from calibration.cli import calibrate_app
from calibration.config import CalibrationConfig
from calibration.errors import ImuCoverageError, InitialGuessError, MissingTopicError, TooLittleMotionError
from calibration.estimate import check_motion
from calibration.inputs import load, parse_initial_guess
from calibration.streams import PoseStream
from datasets.bag_writer import BagWriter
from datasets.records import ImuSample, LidarScan

T0 = 1_700_000_000_000_000_000


def _scan(t_ns: int) -> LidarScan:
    pts = np.random.default_rng(t_ns % 1000).uniform(-5, 5, (100, 3))
    return LidarScan(t_ns, pts, np.full(100, t_ns, np.int64), "lidar_link")


def _imu(t_ns: int) -> ImuSample:
    return ImuSample(t_ns, np.zeros(3), np.array([0.0, 0.0, 9.81]), "imu_link")


def _bag(path, lidar_s=(0.0, 10.0), imu_s=(0.0, 10.0), lidar=True, imu=True):
    with BagWriter(path, fmt="ros2") as writer:
        records = []
        if lidar:
            records += [("/points", _scan(T0 + int(t * 1e9))) for t in np.arange(lidar_s[0], lidar_s[1], 0.1)]
        if imu:
            records += [("/imu", _imu(T0 + int(t * 1e9))) for t in np.arange(imu_s[0], imu_s[1], 0.01)]
        for topic, rec in sorted(records, key=lambda r: r[1].stamp_ns):
            writer.write(topic, rec)
    return path


def test_a_bag_without_an_imu_topic_is_refused_by_name(tmp_path):
    bag = _bag(tmp_path / "b", imu=False)
    with pytest.raises(MissingTopicError, match=r"^no IMU \(sensor_msgs/Imu\) topic in .*b \(topics: /points\)$"):
        load(bag, CalibrationConfig())


def test_a_bag_without_a_lidar_topic_is_refused_and_the_trajectory_option_named(tmp_path):
    bag = _bag(tmp_path / "b", lidar=False)
    with pytest.raises(MissingTopicError, match=r"^no LiDAR \(PointCloud2\) topic in .*b \(topics: /imu\); give the other "
                                                r"sensor's poses with --trajectory FILE.tum$"):
        load(bag, CalibrationConfig())


def test_an_imu_that_covers_none_of_the_lidars_drive_is_refused(tmp_path):
    bag = _bag(tmp_path / "b", lidar_s=(0.0, 10.0), imu_s=(12.0, 14.0))
    with pytest.raises(ImuCoverageError, match=r"^the IMU on /imu \(12\.0-14\.0 s after the first pose of /points\) "
                                               r"covers none of its 9\.9 s: record the IMU for the drive$"):
        load(bag, CalibrationConfig())


def test_an_initial_guess_that_is_not_a_rotation_is_refused():
    with pytest.raises(InitialGuessError, match=r"^initial guess is not a rotation: quaternion \(qx,qy,qz,qw\) has norm 2\.000000, not 1$"):
        parse_initial_guess("0,0,0,0,0,0,2")
    with pytest.raises(InitialGuessError, match=r"^initial guess must be 'x,y,z,qx,qy,qz,qw' \(7 numbers\), got '1,2,3'$"):
        parse_initial_guess("1,2,3")
    T = parse_initial_guess("0.1,0.2,0.3,0,0,0.70710678,0.70710678")
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-8)


def test_a_recording_that_barely_turns_is_too_little_motion_for_anything():
    t = np.arange(30) * 0.1
    poses = PoseStream(t, np.broadcast_to(np.eye(3), (30, 3, 3)), np.column_stack([t, 0 * t, 0 * t]))
    with pytest.raises(TooLittleMotionError, match=r"^too little motion for anything: 30 poses over 2\.9 s, 0\.0 deg of rotation, "
                                                   r"2\.9 m of travel \(needs >= 20 poses and >= 20 deg of rotation\); drive: turn it: turns in place both ways, "
                                                   r"figure-eights; pitch it: drive up and down a slope, over a kerb; roll it: drive across a side slope, put one "
                                                   r"side over a kerb$"):
        check_motion(poses, CalibrationConfig())


def test_the_command_prints_one_line_and_exits_1(tmp_path):
    bag = _bag(tmp_path / "b", imu=False)
    result = CliRunner().invoke(calibrate_app, [str(bag), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines() == [f"orchard-calibrate: error: no IMU (sensor_msgs/Imu) topic in {bag} (topics: /points)"]
    result = CliRunner().invoke(calibrate_app, [str(bag), "-o", str(tmp_path / "out"), "--initial-guess", "0,0,0,0,0,0.5,0.5"])
    assert result.exit_code == 1
    assert "initial guess is not a rotation: quaternion (qx,qy,qz,qw) has norm 0.707107, not 1" in result.output
    assert "Traceback" not in result.output
