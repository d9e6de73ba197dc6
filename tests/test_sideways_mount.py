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


def test_a_lidar_on_its_side_is_tracked_within_two_and_a_half_centimetres_ate(sideways_result):
    # The rolled LiDAR sees the ground only along the travel line and the trunks and canopy from
    # about 3x fewer places than upright. 30 s orchard-rows, seed 1: 0.0317 m ATE with the upright
    # settings, 0.0229 m with the sideways ones (upright mount 0.0100 m).
    assert sideways_result.mode == "lio"
    assert sideways_result.extrinsics["T_base_lidar"] == "/tf_static"
    assert sideways_result.metrics["ate"]["rmse_m"] < 0.025
    assert sideways_result.summary["resets"] == 0
