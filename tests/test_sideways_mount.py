"""Odometry with a LiDAR mounted on its side (rolled 90 degrees: its rings vertical), with the default
settings: the angle of its spin axis from the vertical picks the normals' neighbours and the
registration's information (icp.sideways_*); level, pitched and upside-down mounts keep theirs."""

import math

import numpy as np
import pytest

from datasets.transforms import from_xyz_rpy
from slam.config import IcpConfig, OdometryConfig
from slam.lio import LioOdometry

LEVEL = (IcpConfig().normal_neighbours, IcpConfig().correlation_points)
SIDEWAYS = (IcpConfig().sideways_normal_neighbours, IcpConfig().sideways_correlation_points)


def _mount_settings(rpy):
    """The settings a LiDAR-only odometry takes for a LiDAR at (roll, pitch, yaw) on the base, from
    its first sweep's insert."""
    odometry = LioOdometry(OdometryConfig(), from_xyz_rpy(0.25, 0.0, 1.15, *rpy))
    rng = np.random.default_rng(0)
    ground = np.c_[rng.uniform(-10.0, 10.0, (2000, 2)), np.full(2000, -1.15)]
    odometry.matcher.update_map(ground, np.eye(4))
    return odometry.matcher.mount_settings


@pytest.mark.parametrize("rpy, expected", [
    ((0.0, 0.0, 0.0), LEVEL), ((0.0, 0.3, 0.0), LEVEL), ((0.2, 0.0, 1.0), LEVEL), ((math.pi, 0.0, 0.0), LEVEL),
    ((math.pi / 2, 0.0, 0.0), SIDEWAYS), ((-math.pi / 2, 0.0, 0.5), SIDEWAYS), ((0.0, math.pi / 2, 0.0), SIDEWAYS),
], ids=["level", "pitched", "rolled 0.2", "upside down", "rolled 90", "rolled -90", "pitched 90"])
def test_a_lidar_on_its_side_takes_the_sideways_settings_and_an_upright_one_keeps_its_own(rpy, expected):
    assert _mount_settings(rpy) == expected


@pytest.mark.parametrize("rpy, on_its_side", [
    ((0.0, 0.0, 0.0), False), ((0.0, 0.3, 0.0), False), ((math.pi, 0.0, 0.0), False),
    ((math.pi / 2, 0.0, 0.0), True), ((0.0, math.pi / 2, 0.0), True),
], ids=["level", "pitched", "upside down", "rolled 90", "pitched 90"])
def test_only_a_lidar_on_its_side_has_the_wheel_factor_take_the_bases_sideways_sigma(rpy, on_its_side):
    odometry = LioOdometry(OdometryConfig(), from_xyz_rpy(0.25, 0.0, 1.15, *rpy), np.eye(4))
    ground = np.c_[np.random.default_rng(0).uniform(-10.0, 10.0, (2000, 2)), np.full(2000, -1.15)]
    odometry.matcher.update_map(ground, np.eye(4))
    assert odometry.matcher.on_its_side is on_its_side
    odometry.backend.lidar_on_its_side = odometry.matcher.on_its_side  # as each LiDAR-inertial step sets it
    sigmas = odometry.backend.wheel_sigmas(from_xyz_rpy(x=0.1))
    assert bool(sigmas[4] < sigmas[3]) is on_its_side


def test_the_sideways_settings_take_more_neighbours_and_count_matches_less():
    assert SIDEWAYS[0] > LEVEL[0] and SIDEWAYS[1] > LEVEL[1]


def test_a_matcher_without_a_known_sensor_keeps_the_upright_settings():
    from slam.registration import ScanMatcher

    c = OdometryConfig()
    matcher = ScanMatcher(c.scan, c.icp)
    matcher.update_map(np.random.default_rng(1).uniform(-5.0, 5.0, (500, 3)), np.eye(4))
    assert matcher.mount_settings == LEVEL


@pytest.fixture(scope="module")
def sideways_result(tmp_path_factory):
    from datasets.sim import cached_run
    from slam.pipeline import run_odometry

    run = cached_run("orchard-rows", 30.0, 1, mount={"lidar_rpy_rad": [math.pi / 2, 0.0, 0.0]})
    return run_odometry(run / "bag", tmp_path_factory.mktemp("sideways"), ground_truth=run / "ground_truth.tum")


@pytest.fixture(scope="module")
def upright_result(tmp_path_factory):
    from datasets.sim import cached_run
    from slam.pipeline import run_odometry

    run = cached_run("orchard-rows", 30.0, 1)
    return run_odometry(run / "bag", tmp_path_factory.mktemp("upright"), ground_truth=run / "ground_truth.tum")


def test_a_lidar_on_its_side_is_tracked_within_one_point_eight_centimetres_ate(sideways_result):
    # The rolled LiDAR sees the ground only along the travel line and the trunks and canopy from
    # about 3x fewer places than upright. 30 s orchard-rows, seed 1: 0.0317 m ATE with the upright
    # settings, 0.0229 m with the sideways ones, 0.0222 m before the wheel factor knew the base's
    # sideways motion (BackendConfig.odom_lateral_*), 0.0141 m since.
    assert sideways_result.mode == "lio"
    assert sideways_result.extrinsics["T_base_lidar"] == "/tf_static"
    assert sideways_result.metrics["ate"]["rmse_m"] < 0.018
    assert sideways_result.summary["resets"] == 0


def test_a_lidar_on_its_side_is_tracked_within_twice_the_upright_mounts_ate(sideways_result, upright_result):
    # The same world, seed 1: 0.0222 against 0.0100 m (2.22x) before the wheel factor knew the
    # base's sideways motion; 0.0141 against 0.0100 m (1.41x) since (the upright mount's unchanged).
    assert upright_result.metrics["ate"]["rmse_m"] < 0.0105
    assert sideways_result.metrics["ate"]["rmse_m"] < 2.0 * upright_result.metrics["ate"]["rmse_m"]
