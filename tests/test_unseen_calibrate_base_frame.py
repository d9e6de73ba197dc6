"""orchard-calibrate --base-frame naming a frame the bag's /tf_static does not hold (a typo, or the
robot's 'base_footprint' where the bag says base_link): before, the run went through the whole
odometry and wrote calibration.yaml without T_base_imu and summary.json with base_frame null,
without a word about the frame asked for. Now it is refused at once, with the frames there are."""

import numpy as np
from typer.testing import CliRunner

from calibration.cli import calibrate_app
from calibration.config import CalibrationConfig
from calibration.inputs import load
from datasets.bag_writer import BagWriter
from datasets.records import ImuSample, StaticTransform, Trajectory
from datasets.trajectory_io import write_tum
from datasets.transforms import from_xyz_rpy

runner = CliRunner()
T0 = 1_700_000_000_000_000_000


def bag_and_poses(tmp_path):
    """10 s of an IMU turning at 0.5 rad/s, /tf_static base_link -> lidar_link -> imu_link, and the
    LiDAR's poses over the same 10 s."""
    bag = tmp_path / "bag"
    with BagWriter(bag, fmt="ros2") as writer:
        writer.write_static_transforms([StaticTransform("base_link", "lidar_link", from_xyz_rpy(0.1, 0, 1.2, 0, 0, 0)),
                                        StaticTransform("lidar_link", "imu_link", from_xyz_rpy(-0.1, 0, -0.3, 0, 0, 1.0))], T0)
        for t in np.arange(0.0, 10.0, 0.01):
            writer.write("/imu", ImuSample(T0 + int(t * 1e9), np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 9.81]), "imu_link"))
    stamps = T0 + (np.arange(0.0, 10.0, 0.1) * 1e9).astype(np.int64)
    poses = np.stack([from_xyz_rpy(0, 0, 0, 0, 0, 0.05 * k) for k in range(len(stamps))])
    tum = tmp_path / "poses.tum"
    write_tum(tum, Trajectory(stamps, poses, "map", "lidar_link"))
    return bag, tum


def test_a_base_frame_not_in_tf_static_is_refused_with_the_frames_there_are(tmp_path):
    bag, tum = bag_and_poses(tmp_path)
    result = runner.invoke(calibrate_app, [str(bag), "--trajectory", str(tum), "--base-frame", "base_footprint",
                                           "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        f"orchard-calibrate: error: --base-frame base_footprint is not in /tf_static of {bag} "
        "(frames: base_link, imu_link, lidar_link): T_base_imu needs its transform to lidar_link")


def test_a_base_frame_in_tf_static_gives_the_lidars_mount_in_it(tmp_path):
    bag, tum = bag_and_poses(tmp_path)
    inputs = load(bag, CalibrationConfig(), trajectory=tum, base_frame="base_link")
    assert inputs.base_frame == "base_link"
    np.testing.assert_allclose(inputs.T_base_lidar[:3, 3], [0.1, 0.0, 1.2], atol=1e-9)
