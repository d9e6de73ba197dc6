"""A LiDAR on a 2.65 m mast (the IMU left on the body), odometry with the default settings.

From higher up, the rings a 16-beam sensor draws on the ground lie further out (its lowest beam,
15 degrees down, reaches the ground at 9.9 m from 2.65 m, at 4.3 m from 1.15 m), and it must move
on in proportion before its sweeps are matched: the map's delay grows with the sensor's height
beyond icp.index_delay_height_m (slam/registration.py: ScanMatcher._delay_for_height). With the
delay of a 1.15 m sensor (20 scans) the 30 s orchard-rows bags, seeds 1 / 2, drifted along the row:
ATE 0.0227 / 0.0221 m against 0.0100 / 0.0096 m on the default mount; with 36 scans 0.0145 / 0.0156.
"""

import numpy as np
import pytest

from slam.config import IcpConfig, ScanConfig
from slam.registration import ScanMatcher
from tests.test_unseen_layouts import mount_lidar


def _ground_rings(height_m: float) -> np.ndarray:
    """(N, 3) points a 16-beam sensor `height_m` above flat ground draws on it (beams -15..-1 deg)."""
    depression = np.radians(np.arange(1.0, 16.0, 2.0))
    azimuth = np.radians(np.arange(0.0, 360.0, 1.0))
    reach = height_m / np.tan(depression)
    d, a = np.meshgrid(reach, azimuth)
    return np.c_[d.ravel() * np.cos(a.ravel()), d.ravel() * np.sin(a.ravel()), np.full(d.size, -height_m)]


@pytest.mark.parametrize("height_m, delay", [(1.15, 20), (1.5, 20), (2.65, 35)])
def test_the_map_delay_grows_with_the_sensor_height_above_the_ground(height_m, delay):
    matcher = ScanMatcher(ScanConfig(), IcpConfig())
    matcher.sensor_in_body = np.array([0.0, 0.0, height_m])  # the body on the ground below it
    points = _ground_rings(height_m) + [0.0, 0.0, height_m]
    matcher.update_map(points, np.eye(4))
    assert matcher.sensor_height(points, np.eye(4)) == pytest.approx(height_m, abs=1e-9)
    assert matcher.delay_scans == delay


def test_without_the_sensor_position_the_delay_is_the_configured_one():
    matcher = ScanMatcher(ScanConfig(), IcpConfig())
    matcher.update_map(_ground_rings(2.65) + [0.0, 0.0, 2.65], np.eye(4))
    assert matcher.delay_scans == 20


@pytest.fixture(scope="module")
def mast_odometry(tmp_path_factory):
    from datasets.sim import cached_run
    from slam.pipeline import run_odometry

    run = cached_run("orchard-rows", 30.0, 1, mount=mount_lidar((0.25, 0.0, 2.65), (0.0, 0.0, 0.0)))
    return run_odometry(run / "bag", tmp_path_factory.mktemp("mast_odometry"), ground_truth=run / "ground_truth.tum")


def test_a_lidar_on_a_2_65_m_mast_is_tracked_within_twice_the_default_mounts_ate(mast_odometry):
    assert mast_odometry.mode == "lio"
    assert mast_odometry.summary["resets"] == 0
    assert mast_odometry.metrics["ate"]["rmse_m"] < 0.019  # 0.0145 (0.0227 with a 1.15 m sensor's delay; default mount 0.0100)
