"""What each sensor adds, on one simulated segment where the orchard degeneracy bites: the robot
starts from rest in the headland beside the first row and drives 28 m along it (30 s bag). No fence
and no building: across the track the ground and the row's trunks constrain the scan, along it only
the trunks, 2.5 m apart, do. Each run is compared with the same bag's ground truth."""

import math

import numpy as np
import pytest

from slam.config import OdometryConfig
from slam.pipeline import run_odometry

HEADLAND = {"kind": "waypoints", "start_xy": [-4.0, -4.0], "start_yaw_rad": 0.0, "waypoints_xy": [[34.0, -4.0]]}


@pytest.fixture(scope="module")
def headland_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 30.0, 0, trajectory=HEADLAND, world={"fence": False, "buildings": 0})


def odometry(run, **settings):
    return run_odometry(run / "bag", config=OdometryConfig(**settings), ground_truth=run / "ground_truth.tum")


@pytest.fixture(scope="module")
def lio(headland_run):
    return odometry(headland_run, use_wheel_odometry=False)


@pytest.fixture(scope="module")
def lidar_only(headland_run):
    return odometry(headland_run, use_imu=False, use_wheel_odometry=False)


def ratios(worse, better):
    """(ATE ratio, per-frame RPE ratio) of two results on the same bag."""
    ate = worse.metrics["ate"]["rmse_m"] / better.metrics["ate"]["rmse_m"]
    rpe = worse.metrics["rpe_frame"]["trans_rmse_m"] / better.metrics["rpe_frame"]["trans_rmse_m"]
    return ate, rpe


def test_lidar_inertial_beats_lidar_only_per_frame_along_the_headland(lio, lidar_only):
    # Measured: per-frame RPE 0.0102 m vs 0.102 m (10x), no resets. An IMU that stops contributing
    # brings the ratio to about 1.
    assert lio.mode == "lio" and lidar_only.mode == "lidar"
    assert lio.summary["resets"] == 0 and lidar_only.summary["resets"] == 0
    _, rpe_ratio = ratios(lidar_only, lio)
    assert rpe_ratio > 5.0, f"per-frame RPE LiDAR-only / LiDAR-inertial = {rpe_ratio:.2f}"


@pytest.mark.xfail(strict=True, reason="measured ATE 0.102 m LiDAR-inertial vs 0.140 m LiDAR-only (1.37x). Along this "
                   "degenerate headland the LiDAR-inertial ATE swings between 0.066 and 0.126 m with millimetre changes "
                   "to the first registrations at rest (a static robot's scans register 2-4 cm apart): 0.066 m before "
                   "the coarse first registration, 0.126 m with the rest scans pinned to the first pose")
def test_lidar_inertial_beats_lidar_only_along_the_headland(lio, lidar_only):
    ate_ratio, _ = ratios(lidar_only, lio)
    assert ate_ratio > 1.4, f"ATE LiDAR-only / LiDAR-inertial = {ate_ratio:.2f}"


def test_the_headland_bias_estimates_settle_within_the_noise_model_of_the_run(lio, headland_run):
    # The bias is constant up to its random walk, so over T seconds its estimate is limited by the
    # white noise: sigma = noise_density / sqrt(T) per axis (the simulator's densities: gyro
    # 0.005 rad/s/sqrt(Hz), accel 0.02 m/s^2/sqrt(Hz)), plus the walk over T (5e-5 rad/s^2/sqrt(Hz)
    # * sqrt(T), 5e-4 m/s^3/sqrt(Hz) * sqrt(T)). Bound: 3 sigma of both. Measured at the end
    # (t = 29.9 s): |gyro error| 1.26e-3 rad/s; accel z about 5e-3 m/s^2.
    truth = np.loadtxt(headland_run / "ground_truth_imu_biases.csv", delimiter=",", skiprows=1)
    stamps = lio.biases["stamp_ns"]
    span_s = (stamps[-1] - stamps[0]) * 1e-9
    j = min(np.searchsorted(truth[:, 0], stamps[-1]), len(truth) - 1)
    gyro_bound = 3 * math.hypot(0.005 / math.sqrt(span_s), 5e-5 * math.sqrt(span_s))
    accel_bound = 3 * math.hypot(0.02 / math.sqrt(span_s), 5e-4 * math.sqrt(span_s))
    gyro_err = np.abs(lio.biases["gyro_radps"][-1] - truth[j, 1:4])
    accel_err = np.abs(lio.biases["accel_mps2"][-1] - truth[j, 4:7])
    assert np.all(gyro_err < gyro_bound), (gyro_err, gyro_bound)
    assert accel_err[2] < accel_bound, (accel_err, accel_bound)
    # The gyro truth (|b| = 2.9e-3 rad/s) lies inside that bound, so also beat the zero-bias peer:
    # measured |error| = 0.43 |b|; an estimate stuck at zero gives 1, one frozen at its 0.5 s start about 4.
    assert np.linalg.norm(gyro_err) < 0.7 * np.linalg.norm(truth[j, 1:4]), (gyro_err, truth[j, 1:4])


@pytest.mark.xfail(strict=True, reason="the horizontal accelerometer bias trades against tilt (g * angle) on a "
                   "straight drive: measured errors 0.051, 0.026 m/s^2 at 29 s against a 0.012 m/s^2 3-sigma bound")
def test_the_horizontal_accelerometer_bias_settles_within_the_noise_model_of_the_run(lio, headland_run):
    truth = np.loadtxt(headland_run / "ground_truth_imu_biases.csv", delimiter=",", skiprows=1)
    stamps = lio.biases["stamp_ns"]
    span_s = (stamps[-1] - stamps[0]) * 1e-9
    j = min(np.searchsorted(truth[:, 0], stamps[-1]), len(truth) - 1)
    accel_bound = 3 * math.hypot(0.02 / math.sqrt(span_s), 5e-4 * math.sqrt(span_s))
    accel_err = np.abs(lio.biases["accel_mps2"][-1] - truth[j, 4:7])
    assert np.all(accel_err[:2] < accel_bound), (accel_err, accel_bound)


def test_wheel_odometry_improves_lidar_inertial_odometry_along_the_headland(headland_run, lio):
    # Measured: ATE 0.0747 m with wheels vs 0.102 m without (1.36x), per-frame RPE 0.0088 vs 0.0102 m.
    with_wheels = odometry(headland_run)
    assert with_wheels.topics["odom"] == "/odom" and with_wheels.mode == "lio"
    ate_ratio, _ = ratios(lio, with_wheels)
    assert ate_ratio > 1.2, f"ATE without / with wheels = {ate_ratio:.2f}"


def test_wheel_odometry_improves_lidar_only_odometry_along_the_headland(headland_run, lidar_only):
    # The wheels' increment is the registration's guess; along the row the registration keeps near it.
    # Measured: ATE 0.0884 m with wheels vs 0.140 m without (1.58x), per-frame RPE 0.050 vs 0.102 m.
    # The constant-velocity guess alone gives 1.00x.
    with_wheels = odometry(headland_run, use_imu=False)
    assert with_wheels.topics["odom"] == "/odom" and with_wheels.mode == "lidar"
    ate_ratio, _ = ratios(lidar_only, with_wheels)
    assert ate_ratio > 1.2, f"ATE without / with wheels = {ate_ratio:.2f}"


def test_a_scan_waits_for_the_wheel_odometry_of_its_sweep_end():
    # A bag writes a scan at its sweep start, before the sweep's wheel records: released at once
    # (as before, without an IMU), the nearest record lay 120 ms off and no wheel odometry reached
    # LiDAR-only odometry.
    from datasets.records import LidarScan, WheelOdometry
    from datasets.transforms import make_T
    from slam.pipeline import ScanSync

    def wheels(t_s):
        return WheelOdometry(int(t_s * 1e9), make_T(np.eye(3), np.array([2.0 * t_s, 0.0, 0.0])))

    stamps = np.array([0, 50_000_000, 99_000_000], np.int64)
    sync = ScanSync(has_imu=False, has_odom=True)
    for t in (0.0, 0.02, 0.04, 0.06, 0.08):
        sync.add_odom(wheels(t))
    sync.add_scan(LidarScan(0, np.ones((3, 3)), stamps))
    assert list(sync.ready()) == []
    sync.add_odom(wheels(0.1))
    (_, _, odom), = sync.ready()
    assert odom.stamp_ns == 99_000_000
    assert odom.T_odom_base[0, 3] == pytest.approx(2.0 * 0.099, abs=1e-9)
