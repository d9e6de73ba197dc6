"""Odometry when scans lie metres apart: a fast simulated orchard drive throttled to every 5th scan,
without an IMU, starting on the move (the first registration has no motion model); the
plausibility limits of a car; the settings of the coarse stage."""

import numpy as np
import pytest

from datasets.bag_writer import BagWriter
from datasets.bags import BagReader
from datasets.trajectory_io import read_tum
from datasets.transforms import invert
from slam.backend import NavEstimate
from slam.coarse_registration import distinct_starts, nested_subsample, off_ground
from slam.config import IcpConfig, ImuConfig, OdometryConfig
from slam.lio import LioOdometry
from slam.map_index import MapIndex, voxel_subsample
from slam.pipeline import run_odometry

# 4 m/s between the rows of a 50 m block, no IMU in the bag: at every 5th scan (2 Hz) the
# scans lie up to 2 m apart and the headland turns take 8-10 degrees a scan.
FAST = {"robot": {"max_speed_mps": 4.0, "max_accel_mps2": 2.0},
        "trajectory": {"cruise_speed_mps": 4.0, "turn_speed_mps": 1.5},
        "world": {"rows": 3, "row_length_m": 50.0}, "imu": {"enabled": False},
        "scan2d": {"enabled": False}, "gnss": {"enabled": False}, "odometry": {"enabled": False}}
START_S = 5.0  # at cruise speed by then (the scenario stands still for 2 s, then accelerates)


@pytest.fixture(scope="module")
def fast_drive():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 30.0, 3, **FAST)


def throttled_bag(folder, out, every):
    """The sim's LiDAR topic from START_S on, every `every`-th scan, with its /tf_static."""
    gt = read_tum(folder / "ground_truth.tum")
    with BagReader(folder / "bag") as reader, BagWriter(out, fmt="ros2") as writer:
        n = 0
        for topic, record in reader.records(["/points", "/tf_static"]):
            if topic == "/tf_static":
                writer.write_static_transforms(record, 0)
            elif (record.stamp_ns - gt.stamps_ns[0]) * 1e-9 >= START_S:
                if n % every == 0:
                    writer.write("/points", record)
                n += 1
    return gt


def errors_from_start(run, gt):
    """Position errors (N,) of the run against the truth re-anchored at the first scan, and the
    distance travelled (m)."""
    est = run.trajectory
    idx = np.clip(np.searchsorted(gt.stamps_ns, est.stamps_ns), 0, len(gt) - 1)
    truth = invert(gt.poses[idx[0]]) @ gt.poses[idx]
    length_m = float(np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1).sum())
    return np.linalg.norm(est.poses[:, :3, 3] - truth[:, :3, 3], axis=1), length_m


@pytest.fixture(scope="module")
def every_fifth(fast_drive, tmp_path_factory):
    bag = tmp_path_factory.mktemp("throttled") / "bag"
    gt = throttled_bag(fast_drive, bag, 5)
    return run_odometry(bag), gt


def test_a_throttled_fast_drive_without_imu_keeps_its_drift_below_one_and_a_half_percent(every_fifth, record_property):
    run, gt = every_fifth
    err, length_m = errors_from_start(run, gt)
    record_property("end_drift_pct", float(100 * err[-1] / length_m))
    assert run.mode == "lidar" and run.diagnostics["reset"].sum() == 0
    assert len(run.trajectory) == 50 and length_m == pytest.approx(72.7, abs=2.0)
    # The first registration starts from "no motion" 1.9 m short: the coarse search finds it.
    # Measured: 0.03 m (KISS-ICP's own pipeline: 2.5 m, it locks on the tree behind).
    step_m = float(np.linalg.norm(run.trajectory.poses[1, :3, 3]))
    assert step_m > 1.5 and err[1] < 0.1
    # Measured: 0.30 m end drift over 72.7 m (0.42 %), at most 0.61 m, through a headland turn
    # (before the coarse stage: 57 %; KISS-ICP 1.3.0 on the same scans: 70 %).
    assert err[-1] <= 0.015 * length_m
    assert err.max() <= 1.0


def test_every_scan_of_the_same_drive_stays_within_half_a_percent(fast_drive, tmp_path):
    gt = throttled_bag(fast_drive, tmp_path / "bag", 1)
    run = run_odometry(tmp_path / "bag")
    err, length_m = errors_from_start(run, gt)
    # Measured: 0.23 m over 74.2 m (0.31 %).
    assert err[-1] <= 0.005 * length_m


def test_the_plausibility_limits_let_a_car_on_a_highway_through_and_catch_a_diverged_state():
    odo = LioOdometry(OdometryConfig(), np.eye(4), np.eye(4))
    car = NavEstimate(np.eye(4), np.array([33.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))  # 120 km/h
    assert odo._implausible(car) is None
    diverged = NavEstimate(np.eye(4), np.array([90.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    assert odo._implausible(diverged) == "implausible velocity 90.0 m/s"
    biased = NavEstimate(np.eye(4), np.zeros(3), np.array([0.0, 0.0, 0.3]), np.zeros(3))
    assert odo._implausible(biased) == "implausible IMU bias"


def test_large_motion_settings_are_validated():
    with pytest.raises(ValueError, match="coarse_voxels_m must be positive sizes"):
        IcpConfig(coarse_voxels_m=(1.0, -0.5))
    with pytest.raises(ValueError, match="max_correspondence_m must be positive"):
        IcpConfig(max_correspondence_m=0.0)
    with pytest.raises(ValueError, match="index_delay_m must be positive"):
        IcpConfig(index_delay_m=-1.0)
    with pytest.raises(ValueError, match="unconverged_step must be >= 0"):
        IcpConfig(unconverged_step=-0.01)
    with pytest.raises(ValueError, match="coarse_screen_iterations must be >= 1"):
        IcpConfig(coarse_screen_iterations=0)
    with pytest.raises(ValueError, match="coarse_retry_candidates must be >= 1"):
        IcpConfig(coarse_retry_candidates=0)
    with pytest.raises(ValueError, match="coarse_retry_screen_iterations must be >= 1"):
        IcpConfig(coarse_retry_screen_iterations=0)
    with pytest.raises(ValueError, match="stall_iterations must be >= 0"):
        IcpConfig(stall_iterations=-1)
    with pytest.raises(ValueError, match="stall_step must be positive"):
        IcpConfig(stall_step=0.0)
    with pytest.raises(ValueError, match="max_accel_change_mps2 must be >= 0"):
        ImuConfig(max_accel_change_mps2=-1.0)
    with pytest.raises(ValueError, match="max_speed_mps must be positive"):
        ImuConfig(max_speed_mps=0.0)


def test_the_coarse_stage_s_ground_mask_and_nested_subsamples_are_the_direct_ones():
    rng = np.random.default_rng(5)
    pts = rng.uniform(-30.0, 30.0, (20000, 3)) * [1.0, 1.0, 0.1]
    centre, radius = np.array([3.0, -2.0]), 20.0
    # Reference: the lowest point of each 2 m column among those within the radius, by sorting.
    near = np.linalg.norm(pts[:, :2] - centre, axis=1) < radius
    cells = np.floor(pts[near, :2] / 2.0)
    _, column = np.unique(cells, axis=0, return_inverse=True)
    floor = np.full(column.max() + 1, np.inf)
    np.minimum.at(floor, column.ravel(), pts[near, 2])
    expected = np.zeros(len(pts), bool)
    expected[near] = pts[near, 2] > floor[column.ravel()] + 0.3
    np.testing.assert_array_equal(off_ground(pts, 2.0, 0.3, centre, radius), expected)
    fine = pts[voxel_subsample(pts, 0.25)]
    for voxel_m in (0.25, 0.5, 1.0, 4.0, 0.75):  # 0.75 does not nest: taken from all the points
        np.testing.assert_array_equal(nested_subsample(pts, fine, 0.25, voxel_m), pts[voxel_subsample(pts, voxel_m)])


def test_the_map_near_the_guess_is_the_index_s_points_within_the_radius_in_their_order():
    rng = np.random.default_rng(7)
    index = MapIndex(0.3, 8, size=16, rows=8)  # the table and the rows grow, and a prune moves rows
    for _ in range(5):
        index.insert(rng.uniform(-40.0, 40.0, (6000, 3)) * [1.0, 1.0, 0.1])
    index.prune(np.array([5.0, 0.0, 0.0]), 38.0)
    every = index.voxel_points()
    centre, radius = np.array([-6.0, 4.0]), 25.0
    near = every[(every[:, 0] - centre[0]) ** 2 + (every[:, 1] - centre[1]) ** 2 < radius**2]
    assert 0 < len(near) < len(every)
    np.testing.assert_array_equal(index.voxel_points_near(centre, radius), near)
    # What the search keeps of it is what it kept of the whole map
    np.testing.assert_array_equal(near[off_ground(near, centre_xy=centre, radius_m=radius)],
                                  every[off_ground(every, centre_xy=centre, radius_m=radius)])


def test_starts_that_screening_brings_together_are_refined_once():
    points = np.random.default_rng(3).uniform(-20.0, 20.0, (500, 3))
    shifted = lambda x, yaw=0.0: np.array([[np.cos(yaw), -np.sin(yaw), 0, x], [np.sin(yaw), np.cos(yaw), 0, 0],
                                           [0, 0, 1, 0], [0, 0, 0, 1.0]])
    # The guess and a shift screened to 6 cm apart (as KITTI's from rest), a third 2 m off, a fourth
    # where the first is but turned 1 degree (0.35 m at 20 m)
    screened = [shifted(0.64), shifted(0.70), shifted(2.7), shifted(0.64, np.radians(1.0))]
    fits = np.array([0.869, 0.873, 0.85, 0.86])
    assert distinct_starts(screened, fits, np.ones(4, bool), points, 0.25) == [1, 2, 3]
    assert distinct_starts(screened, fits, np.array([True, False, False, True]), points, 0.25) == [0, 3]
    assert distinct_starts(screened, np.full(4, 0.87), np.ones(4, bool), points, 0.25) == [0, 2, 3]  # equals: the first
