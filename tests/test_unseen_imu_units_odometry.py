"""orchard-odometry on an IMU whose accelerations are in g instead of m/s^2. Before, the static
start took the missing 8.8 m/s^2 for an accelerometer bias, the smoother reset on it at every scan
(55 resets of 60 scans, 'implausible IMU bias'), and the run ended with exit 0, ATE 11.6 -> 30.3
mm and no warning. Now a static start whose specific force is not within half of g is refused in
one line that names the likely cause.

A gyro in deg/s (57.3x its rad/s) ran to exit 0 too: the registrations start from its prediction
and follow it (orchard-rows 20 s seed 0: 195 resets of 200 scans, ATE 11.4 m). Now two scans the
gyro says turned beyond its noise and bias are registered LiDAR-only and the angles compared."""

import dataclasses
import re

import numpy as np
import pytest
from typer.testing import CliRunner

from datasets.records import ImuSample, LidarScan
from slam.config import ImuConfig
from slam.errors import ImuUnitsError
from slam.initialization import initialise
from tests.conftest import copy_sim_bag

rng = np.random.default_rng(0)


def at_rest(accel_mps2):
    return rng.normal(0, 1e-3, (100, 3)), np.asarray(accel_mps2) + rng.normal(0, 1e-2, (100, 3))


@pytest.mark.parametrize("accel", [(0.0, 0.0, 1.0), (0.02, 0.01, 981.0)])
def test_a_static_start_in_other_units_than_m_per_s2_is_refused(accel):
    with pytest.raises(ImuUnitsError) as err:
        initialise(*at_rest(accel), ImuConfig())
    norm = np.linalg.norm(accel)
    assert str(err.value) == (f"the IMU's specific force at rest is {norm:.2f} m/s^2, not about 9.81: accelerations "
                              "in g or another unit instead of m/s^2? (use_imu: false runs LiDAR-only)")


def test_a_static_start_with_an_accelerometer_offset_still_starts():
    init = initialise(*at_rest((0.3, -0.2, 10.4)), ImuConfig())
    assert init.static and np.linalg.norm(init.accel_bias_mps2) == pytest.approx(10.4 - 9.80665, abs=0.05)


def test_orchard_odometry_names_it(tmp_path):
    from datasets.sim import cached_run
    from slam.cli import odometry_app

    def in_g(topic, record):
        if topic == "/imu":
            record = dataclasses.replace(record, accel=record.accel / 9.80665)
        return [(topic, record)]

    bag = copy_sim_bag(cached_run("orchard-rows", 20.0, 0) / "bag", tmp_path / "bag", in_g)
    result = CliRunner().invoke(odometry_app, [str(bag), "--end", "3", "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        "orchard-odometry: error: the IMU's specific force at rest is 1.00 m/s^2, not about 9.81: accelerations "
        "in g or another unit instead of m/s^2? (use_imu: false runs LiDAR-only)")


def in_deg_per_s(topic, record):
    if topic == "/imu":
        record = dataclasses.replace(record, gyro=np.degrees(record.gyro))
    return [(topic, record)]


GYRO_REFUSAL = re.compile(r"orchard-odometry: error: the gyro on /imu turns (\S+) deg between the scans at (\S+) and "
                          r"(\S+) s, the LiDAR registered without it (\S+) deg: rates in deg/s instead of rad/s\? "
                          r"\(use_imu: false runs LiDAR-only\)")


def true_turn_deg(run, t0_s, t1_s):
    from scipy.spatial.transform import Rotation

    from datasets.trajectory_io import read_tum

    truth = read_tum(run / "ground_truth_lidar_link.tum")
    i, j = np.searchsorted(truth.stamps_ns, np.round(np.array([t0_s, t1_s]) * 1e9).astype(np.int64))
    return np.degrees(Rotation.from_matrix(truth.poses[i, :3, :3].T @ truth.poses[j, :3, :3]).magnitude())


def test_orchard_odometry_refuses_a_gyro_in_degrees_per_second(tmp_path):
    from datasets.sim import cached_run
    from slam.cli import odometry_app

    run = cached_run("orchard-rows", 20.0, 0)
    bag = copy_sim_bag(run / "bag", tmp_path / "bag", in_deg_per_s)
    result = CliRunner().invoke(odometry_app, [str(bag), "--end", "12", "-o", str(tmp_path / "run")])
    assert result.exit_code == 1
    match = GYRO_REFUSAL.fullmatch(result.output.strip().splitlines()[-1])
    assert match, result.output.strip().splitlines()[-1]
    gyro_deg, t0_s, t1_s, lidar_deg = (float(v) for v in match.groups())
    truth_deg = true_turn_deg(run, t0_s, t1_s)  # 0.43 deg over 0.3 s at 10 s (gyro 43.2, LiDAR 0.21)
    assert lidar_deg == pytest.approx(truth_deg, abs=0.5)
    assert gyro_deg > 20 * truth_deg


def test_orchard_odometry_runs_on_the_same_gyro_in_rad_per_s(tmp_path):
    import json

    from datasets.sim import cached_run
    from slam.cli import odometry_app

    run = cached_run("orchard-rows", 20.0, 0)
    result = CliRunner().invoke(odometry_app, [str(run / "bag"), "--end", "12", "-o", str(tmp_path / "run"),
                                               "--ground-truth", str(run / "ground_truth.tum"), "--json"])
    assert result.exit_code == 0, result.output
    # the check lets the IMU in: LiDAR-inertial throughout, no reset, and as accurate as the odometry is
    # on this bag (measured ATE 0.0117 m; the same gyro in deg/s ran to 11.4 m before the check)
    summary = json.loads(result.stdout)
    assert summary["mode"] == "lio" and summary["resets"] == 0 and summary["scans"] == 121  # 0-12 s at 10 Hz
    assert summary["ate_rmse_m"] < 0.025


def gyro_check(bag):
    """slam.gyro_units.GyroUnitsCheck over the bag's scans and IMU samples, as the pipeline hands them."""
    from datasets.bags import BagReader
    from datasets.transforms import invert
    from slam.config import OdometryConfig
    from slam.gyro_units import GyroUnitsCheck
    from slam.pipeline import ScanSync

    with BagReader(bag) as reader:
        tf = reader.static_transforms()
        T_imu_lidar = invert(tf.lookup("base_link", "imu_link")) @ tf.lookup("base_link", "lidar_link")
        check, sync = GyroUnitsCheck("/imu", OdometryConfig(), T_imu_lidar), ScanSync(True)
        for topic, record in reader.records(["/points", "/imu"]):
            sync.add_imu(record) if topic == "/imu" else sync.add_scan(record)
            for _ in check.watch(sync.ready()):
                pass
            if check.done:
                break
    return check


def turning_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 30.0, 0, world={"rows": 4, "row_length_m": 12.0},  # a headland turn at 8 s
                      trajectory={"cruise_speed_mps": 2.0, "turn_speed_mps": 0.8},
                      robot={"max_speed_mps": 2.0}, scan2d={"enabled": False}, gnss={"enabled": False})


def test_a_gyro_in_rad_per_s_agrees_with_the_lidar_in_a_turn():
    run = turning_run()
    check = gyro_check(run / "bag")
    assert check.done and len(check.pairs) == 1
    pair = check.pairs[0]
    truth_deg = true_turn_deg(run, pair["t0_s"], pair["t1_s"])  # 10.7 deg over 0.8 s (gyro 11.4, LiDAR 10.4)
    assert pair["agree"] and not pair["disagree"]
    assert np.degrees(pair["gyro_rad"]) == pytest.approx(truth_deg, abs=1.0)
    assert np.degrees(pair["lidar_rad"]) == pytest.approx(truth_deg, abs=1.0)


def test_the_same_turn_in_deg_per_s_is_refused(tmp_path):
    run = turning_run()
    bag = copy_sim_bag(run / "bag", tmp_path / "bag", in_deg_per_s)
    with pytest.raises(ImuUnitsError, match=r"rates in deg/s instead of rad/s\?"):
        gyro_check(bag)


def ground_sweep(t_ns, yaw_rad, height_m=1.5):
    """A sweep that sees flat ground only: rings about the sensor, which look alike at every yaw."""
    elevation = np.radians(np.arange(-15.0, -1.0, 2.0))
    azimuth = np.radians(np.arange(0.0, 360.0, 0.2)) - yaw_rad
    r = height_m / np.tan(-elevation)
    points = np.column_stack([(r[:, None] * np.cos(azimuth)).ravel(), (r[:, None] * np.sin(azimuth)).ravel(),
                              np.full(len(r) * len(azimuth), -height_m)])
    return LidarScan(t_ns, points, np.full(len(points), t_ns, np.int64))


def test_a_turn_the_scans_cannot_see_is_not_refused():
    # Turning at 0.5 rad/s over flat ground: from no rotation and from the gyro's the registrations
    # fit alike (1.0 / 1.0), so the LiDAR says nothing; taking the first (0.00 deg) refused it.
    from slam.config import OdometryConfig
    from slam.gyro_units import GyroUnitsCheck

    check = GyroUnitsCheck("/imu", OdometryConfig(), np.eye(4))
    for k in range(1, 30):
        t_ns = k * 100_000_000
        samples = [ImuSample(s, np.array([0.0, 0.0, 0.5]), np.array([0.0, 0.0, 9.81]))
                   for s in range(t_ns - 95_000_000, t_ns + 1, 5_000_000)]
        check.see(ground_sweep(t_ns, 0.5 * t_ns * 1e-9), samples)
    assert check.pairs == [] and not check.done
