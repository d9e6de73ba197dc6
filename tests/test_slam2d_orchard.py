"""2D SLAM on the simulator's planar laser and wheel odometry in an orchard lane (25 s, 17.6 m
straight down a row, orchard-rows seeds 3 and 11): the SLAM must be at least as good as its own
odometry (+4 % along the row; here: half its ATE) and travel the true length. The planar scan is
the height band of the 3D sweep, so it holds the ground wherever it rises into the band (about a
quarter of the points, arcs around the sensor); the submaps leave such returns out."""

import numpy as np
import pytest

from datasets.metrics import ate, matched_poses
from datasets.trajectory_io import read_tum
from slam.map_pipeline import MapPipelineConfig, build_map


def mapped_lane(tmp_path_factory, seed: int):
    """(ground truth, SLAM trajectory, odometry-only trajectory) of the lane's LaserScan + /odom."""
    from datasets.sim import cached_run

    folder = cached_run("orchard-rows", 25.0, seed)
    slam_out, odom_out = tmp_path_factory.mktemp(f"slam{seed}"), tmp_path_factory.mktemp(f"odom{seed}")
    build_map(folder / "bag", slam_out, scan_topic="/scan")
    build_map(folder / "bag", odom_out, MapPipelineConfig(laser_slam=False), scan_topic="/scan")
    return (read_tum(folder / "ground_truth.tum"), read_tum(slam_out / "trajectory.tum"),
            read_tum(odom_out / "trajectory.tum"))


@pytest.fixture(scope="module")
def lane(tmp_path_factory):
    return mapped_lane(tmp_path_factory, 3)


@pytest.fixture(scope="module")
def lane_seed11(tmp_path_factory):
    return mapped_lane(tmp_path_factory, 11)


def path_length_m(poses: np.ndarray, every: int) -> float:
    return float(np.linalg.norm(np.diff(poses[::every, :2, 3], axis=0), axis=1).sum())


def travelled_m(estimate, truth, every: int = 10) -> tuple[float, float]:
    """(estimated, true) path length over every `every`-th matched pose (1 s at 10 Hz: the
    scan-to-scan jitter left out)."""
    est, ref, _ = matched_poses(estimate, truth)
    return path_length_m(est, every), path_length_m(ref, every)


def test_slam_in_an_orchard_lane_is_at_least_as_good_as_the_wheel_odometry(lane):
    """Measured 0.046 m against the odometry's 0.204 (0.254 while the ground the planar scan holds
    entered the submaps: the matches held it still and slid back along the row)."""
    truth, slam, odom = lane
    assert ate(slam, truth)["rmse_m"] <= 0.5 * ate(odom, truth)["rmse_m"]


def test_slam_in_another_orchard_lane_is_at_least_as_good_as_the_wheel_odometry(lane_seed11):
    truth, slam, odom = lane_seed11
    assert ate(slam, truth)["rmse_m"] <= 0.5 * ate(odom, truth)["rmse_m"]   # measured 0.086 vs 0.284 (was 0.311)


def test_the_wheel_odometry_of_the_lane_is_what_the_slam_must_beat(lane):
    truth, _, odom = lane
    assert 0.15 < ate(odom, truth)["rmse_m"] < 0.25          # measured 0.204 m: +4 % along the row
    est, ref = travelled_m(odom, truth)
    assert 1.03 < est / ref < 1.05


def test_slam_in_an_orchard_lane_travels_the_true_length_within_one_percent(lane):
    truth, slam, _ = lane
    est, ref = travelled_m(slam, truth)
    assert abs(est / ref - 1.0) <= 0.01                      # measured 0.999 (the odometry: 1.038)


def test_slam_in_another_orchard_lane_travels_the_true_length_within_one_percent(lane_seed11):
    truth, slam, _ = lane_seed11
    est, ref = travelled_m(slam, truth)
    assert abs(est / ref - 1.0) <= 0.01                      # measured 0.994 (was 0.957; the odometry 1.050)
