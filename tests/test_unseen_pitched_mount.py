"""Odometry with a LiDAR pitched 0.3 rad down, with the default settings, against the ground truth.
Its beams reach the canopy and trunks only behind it: 9-13 % of a scan lies off the ground in the
first 6 s (31 % level), and the ground observes height, roll and pitch only."""

import numpy as np
import pytest

from slam.pipeline import run_odometry

PITCH_RAD = 0.3


# ATE bound (m) per seed of the 25 s orchard bag: plain subsamples (subsample seeds 0 / 1 / 2) gave
# seed 11 0.115 / 0.151 / 0.098, seed 3 0.068 / 0.076 / 0.070; a third of them off the ground
# (icp.structure_share) 0.060 / 0.061 / 0.052 and 0.043 / 0.045 / 0.049.
ATE_BOUND_M = {11: 0.08, 3: 0.06}


@pytest.fixture(scope="module", params=sorted(ATE_BOUND_M))
def pitched_result(request, tmp_path_factory):
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", 25.0, request.param, mount={"lidar_rpy_rad": [0.0, PITCH_RAD, 0.0]})
    result = run_odometry(run / "bag", tmp_path_factory.mktemp(f"pitched{request.param}"),
                          ground_truth=run / "ground_truth.tum")
    return request.param, result


def test_a_lidar_pitched_a_third_of_a_radian_is_tracked_within_its_bound(pitched_result):
    seed, result = pitched_result
    assert result.mode == "lio"
    assert result.metrics["ate"]["rmse_m"] < ATE_BOUND_M[seed]
    assert result.summary["resets"] == 0


def _ground_and_posts(rng, ground: int, posts: int) -> np.ndarray:
    """(ground + posts, 3) points: flat ground within 20 m and vertical posts 0.5-2.5 m tall."""
    flat = np.c_[rng.uniform(-20.0, 20.0, (ground, 2)), rng.normal(0.0, 0.01, ground)]
    bases = rng.uniform(-20.0, 20.0, (posts, 2))
    return np.concatenate([flat, np.c_[bases, rng.uniform(0.5, 2.5, posts)]])


def test_the_registered_subsample_holds_the_structure_share_off_the_ground_and_keeps_its_ground():
    from slam.config import IcpConfig, ScanConfig
    from slam.registration import ScanMatcher

    source = _ground_and_posts(np.random.default_rng(0), 3600, 400)  # 10 % off the ground
    plain = ScanMatcher(ScanConfig(), IcpConfig(structure_share=0.0))._subsample(source, np.eye(4))
    shared = ScanMatcher(ScanConfig(), IcpConfig(structure_share=0.3))._subsample(source, np.eye(4))
    assert len(plain) == 1200
    assert np.array_equal(shared[:1200], plain)  # the random subsample, then the structure it lacked
    assert np.count_nonzero(source[shared, 2] > 0.3) == 360
    assert len(np.unique(shared)) == len(shared)
    # A scan with too little structure gives all it has; one with enough, the plain subsample.
    scarce = _ground_and_posts(np.random.default_rng(1), 3900, 100)
    assert np.count_nonzero(scarce[ScanMatcher(ScanConfig(), IcpConfig(structure_share=0.3))._subsample(
        scarce, np.eye(4)), 2] > 0.3) == 100
    rich = _ground_and_posts(np.random.default_rng(2), 2000, 2000)
    assert np.array_equal(ScanMatcher(ScanConfig(), IcpConfig(structure_share=0.3))._subsample(rich, np.eye(4)),
                          ScanMatcher(ScanConfig(), IcpConfig(structure_share=0.0))._subsample(rich, np.eye(4)))
