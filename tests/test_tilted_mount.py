"""Odometry with a LiDAR pitched down (as mounted to see the ground near the robot), with the
setting such a mount needs (icp.index_delay_min_m, off by default), against the ground truth."""

import numpy as np
import pytest

from slam.pipeline import run_odometry

PITCH_RAD = 0.2


@pytest.fixture(scope="module")
def pitched_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 25.0, 3, mount={"lidar_rpy_rad": [0.0, PITCH_RAD, 0.0]})


@pytest.fixture(scope="module")
def pitched_result(pitched_run, tmp_path_factory):
    from slam.config import IcpConfig, OdometryConfig

    out = tmp_path_factory.mktemp("pitched")
    config = OdometryConfig(icp=IcpConfig(index_delay_min_m=1.5))
    return run_odometry(pitched_run / "bag", out, config=config, ground_truth=pitched_run / "ground_truth.tum")


def test_the_pitched_lidar_extrinsic_comes_from_the_bag(pitched_run):
    from datasets.bags import BagReader

    with BagReader(pitched_run / "bag") as bag:
        T = bag.static_transforms().lookup("base_link", "lidar_link")
    pitch = np.arctan2(-T[2, 0], T[0, 0])
    assert pitch == pytest.approx(PITCH_RAD, abs=1e-6)


def test_a_pitched_lidar_is_tracked_within_four_centimetres_ate(pitched_result):
    # The rings a pitched LiDAR draws on the ground lie close to it: matched while the robot sped up
    # from rest they pulled it back (0.105 m ATE, the default); matched only once it has moved 1.5 m on, 0.027 m.
    assert pitched_result.mode == "lio"
    assert pitched_result.extrinsics["T_base_lidar"] == "/tf_static"
    assert pitched_result.metrics["ate"]["rmse_m"] < 0.04
    assert pitched_result.summary["resets"] == 0
