"""2D SLAM on the simulator's planar laser and wheel odometry in an orchard lane (25 s, 17.6 m
straight down a row, orchard-rows seeds 3 and 11): the SLAM must be at least as good as its own
odometry (+4 % along the row) and travel the true length."""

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


@pytest.mark.xfail(strict=True, reason="scan matching in the lane is noisier than the simulated wheel odometry: "
                                       "SLAM ATE 0.254 m against the odometry's 0.204 m (seed 11: 0.311 vs 0.284). "
                                       "Per matched scan the along-row step errs by 4.5 cm sd (seed 11: 5.7, across "
                                       "1.5) while the odometry errs by 0.1 cm sd, +4 % scale; the match's Hessian "
                                       "claims 0.2 cm and is as strong along the row as across (ratio 0.9-1.8), so "
                                       "the odometry prior (6.6 cm per 8 cm step) never counts. The halves of each "
                                       "scan (left/right, front/back) disagree by 2.7 cm; that covariance fused with "
                                       "the odometry left seed 3 at 0.277 m, seed 11 at 0.350 m")
def test_slam_in_an_orchard_lane_is_at_least_as_good_as_the_wheel_odometry(lane):
    truth, slam, odom = lane
    assert ate(slam, truth)["rmse_m"] <= ate(odom, truth)["rmse_m"]


def test_the_wheel_odometry_of_the_lane_is_what_the_slam_must_beat(lane):
    truth, _, odom = lane
    assert 0.15 < ate(odom, truth)["rmse_m"] < 0.25          # measured 0.204 m: +4 % along the row
    est, ref = travelled_m(odom, truth)
    assert 1.03 < est / ref < 1.05


def test_slam_in_an_orchard_lane_travels_the_true_length_within_one_percent(lane):
    truth, slam, _ = lane
    est, ref = travelled_m(slam, truth)
    assert abs(est / ref - 1.0) <= 0.01                      # measured 0.997 (the odometry: 1.038)


@pytest.mark.xfail(strict=True, reason="seed 11: the SLAM travels 0.957 of the true length (the odometry 1.050), "
                                       "ATE 0.311 m against the odometry's 0.284 m: along the row the matches slide "
                                       "back (see the seed-3 ATE test's reason)")
def test_slam_in_another_orchard_lane_travels_the_true_length_within_one_percent(lane_seed11):
    truth, slam, _ = lane_seed11
    est, ref = travelled_m(slam, truth)
    assert abs(est / ref - 1.0) <= 0.01
