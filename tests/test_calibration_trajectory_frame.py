"""`orchard-calibrate BAG --trajectory FILE.tum` with the poses in a frame the bag's /tf_static does
not name (a TUM file of a 'velodyne' frame, the bag's LiDAR being lidar_link): the prior silently
became the identity (summary: prior_source "none (identity)"; on a 60 s drive the unobservable
vertical lever arm then came out 0 instead of the /tf_static's -0.35 m). Now it says so."""

import warnings

import numpy as np
import pytest

from calibration.config import CalibrationConfig
from calibration.inputs import load
from datasets.bag_writer import BagWriter
from datasets.records import ImuSample, StaticTransform, Trajectory
from datasets.trajectory_io import write_tum
from datasets.transforms import from_xyz_rpy

T0 = 1_700_000_000_000_000_000


def _bag_and_poses(tmp_path, frame):
    bag = tmp_path / "bag"
    with BagWriter(bag, fmt="ros2") as writer:
        writer.write_static_transforms([StaticTransform("lidar_link", "imu_link", from_xyz_rpy(-0.1, 0, -0.3, 0, 0, 1.0))], T0)
        for t in np.arange(0.0, 10.0, 0.01):
            writer.write("/imu", ImuSample(T0 + int(t * 1e9), np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 9.81]), "imu_link"))
    stamps = T0 + (np.arange(0.0, 10.0, 0.1) * 1e9).astype(np.int64)
    poses = np.stack([from_xyz_rpy(0, 0, 0, 0, 0, 0.05 * k) for k in range(len(stamps))])
    tum = tmp_path / "poses.tum"
    write_tum(tum, Trajectory(stamps, poses, "map", frame))
    return bag, tum


def test_poses_in_a_frame_tf_static_does_not_name_are_said_to_give_no_prior(tmp_path):
    bag, tum = _bag_and_poses(tmp_path, "velodyne")
    with pytest.warns(UserWarning) as caught:
        inputs = load(bag, CalibrationConfig(), trajectory=tum)
    assert inputs.prior.source == "none (identity)"
    assert [str(w.message) for w in caught] == [
        f"the poses' frame 'velodyne' ({tum}) is not in /tf_static (frames: imu_link, lidar_link): no prior from it, "
        "unobservable parts keep the identity (name the frame in the file's '# frame:' line, or give --initial-guess)"]


def test_poses_in_the_lidar_frame_take_the_prior_from_tf_static_without_a_word(tmp_path):
    bag, tum = _bag_and_poses(tmp_path, "lidar_link")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        inputs = load(bag, CalibrationConfig(), trajectory=tum)
    assert inputs.prior.source == "/tf_static"
    np.testing.assert_allclose(inputs.prior.T_lidar_imu[:3, 3], [-0.1, 0.0, -0.3], atol=1e-9)
