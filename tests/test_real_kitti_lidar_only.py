"""The shared KITTI frames (30 HDL-64 scans, about 24 m) through `run_odometry` in LiDAR-only mode.

The frames become a ROS 2 bag (no IMU topic, no /tf_static) as a user would record them; the
odometry runs with its default (orchard) settings.
"""

import numpy as np
import pytest

from datasets.bag_writer import BagWriter
from datasets.kitti import read_kitti_frames
from datasets.metrics import rpe
from slam.pipeline import run_odometry
from tests.conftest import require_file


@pytest.fixture(scope="module")
def kitti_frames(shared_data):
    return read_kitti_frames(require_file(shared_data / "kitti_frames"))


@pytest.fixture(scope="module")
def run(kitti_frames, tmp_path_factory):
    bag = tmp_path_factory.mktemp("kitti") / "frames_bag"
    with BagWriter(bag, fmt="ros2", lidar_layout="velodyne") as writer:
        for scan in kitti_frames.scans():
            writer.write("/velodyne_points", scan)
    return run_odometry(bag)


def test_kitti_frames_run_lidar_only_in_the_lidar_frame(run, kitti_frames):
    assert run.mode == "lidar"
    # KITTI's clouds carry no per-point time: the Velodyne layout's time field is written as zeros
    assert run.warnings == ["the scans on /velodyne_points give every point of a sweep the same time: "
                            "sweeps are not deskewed", "no IMU topic: LiDAR-only odometry (constant-velocity model)"]
    assert run.base_frame == "velodyne"
    assert run.extrinsics["T_base_lidar"] == "identity (sensor is the base)"
    assert np.array_equal(run.trajectory.stamps_ns, kitti_frames.reference.stamps_ns)
    assert run.diagnostics["reset"].sum() == 0


def test_end_point_drift_is_within_two_percent_of_the_distance_travelled(run, kitti_frames, record_property):
    # Measured: 0.135 m over 24.4 m (0.55 %). Both trajectories start at the identity.
    ref = kitti_frames.reference
    drift_m = float(np.linalg.norm(run.trajectory.poses[-1, :3, 3] - ref.poses[-1, :3, 3]))
    record_property("end_point_drift_pct", float(100 * drift_m / ref.length_m))
    assert ref.length_m == pytest.approx(24.4, abs=0.5)
    assert run.trajectory.length_m == pytest.approx(ref.length_m, rel=0.02)
    assert drift_m <= 0.02 * ref.length_m


def test_per_frame_relative_pose_error_is_centimetres_and_hundredths_of_a_degree(run, kitti_frames, record_property):
    # Measured: 1.8 cm and 0.065 deg RMSE over 29 frame pairs (2.4 % of the 0.84 m per frame).
    errors = rpe(run.trajectory, kitti_frames.reference, 1, unit="frames")
    record_property("rpe_frame_trans_rmse_m", float(errors["trans_rmse_m"]))
    record_property("rpe_frame_rot_rmse_deg", float(errors["rot_rmse_deg"]))
    assert errors["n"] == 29
    assert errors["trans_rmse_m"] <= 0.04
    assert errors["rot_rmse_deg"] <= 0.15
