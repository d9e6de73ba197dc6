"""orchard-calibrate --trajectory on another clock (poses stamped from 0 against a bag in another
epoch): before, every pose was cropped away and the run said 'too little motion for anything: 0
poses over 0.0 s', advice on how to drive. Now it names the clocks: both spans, 'another clock?'."""

import numpy as np
from typer.testing import CliRunner

from calibration.cli import calibrate_app
from datasets.bag_writer import BagWriter
from datasets.records import ImuSample, Trajectory
from datasets.trajectory_io import write_tum

runner = CliRunner()
T0_NS = 1_000_000_000_000


def imu_bag(tmp_path):
    """3 s of a still IMU at 100 Hz from T0."""
    with BagWriter(tmp_path / "bag", fmt="ros2") as bag:
        for k in range(300):
            bag.write("/imu", ImuSample(T0_NS + k * 10_000_000, np.zeros(3), np.array([0.0, 0.0, 9.81]), "imu_link"))
    return tmp_path / "bag"


def poses(path, t0_ns):
    stamps = t0_ns + np.arange(0, 3_000_000_000, 100_000_000, dtype=np.int64)
    write_tum(path, Trajectory(stamps, np.repeat(np.eye(4)[None], stamps.size, 0), "world", "lidar_link"))
    return path


def test_poses_on_another_clock_are_named_as_such(tmp_path):
    from_zero = poses(tmp_path / "from_zero.tum", 0)
    result = runner.invoke(calibrate_app, [str(imu_bag(tmp_path)), "--trajectory", str(from_zero), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-calibrate: error: no pose of {from_zero} lies within the IMU's time span on /imu "
        "(poses 0.000-2.900 s, IMU 1000.000-1002.990 s: another clock?)")


def test_poses_on_the_imus_clock_get_past_the_clock_check_to_the_motion_check(tmp_path):
    same = poses(tmp_path / "same.tum", T0_NS)
    result = runner.invoke(calibrate_app, [str(imu_bag(tmp_path)), "--trajectory", str(same), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert "too little motion for anything: 30 poses over 2.9 s" in result.output
