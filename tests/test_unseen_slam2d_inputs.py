"""2D SLAM inputs a user may bring that the logs of the benchmarks do not: CARMEN logs whose
odometry never moves."""

from __future__ import annotations

import numpy as np
import pytest

from slam.pose2d import from_matrix
from slam.slam2d_eval import trajectory_error
from tests.test_slam2d import simulated_log, write_carmen_log

SCANS = 250  # 25 m of the ring corridor, one corner


@pytest.fixture(scope="module")
def ring():
    scans, truth, odom = simulated_log(seed=3)
    return scans[:SCANS], truth[:SCANS], odom[:SCANS]


def test_a_log_whose_odometry_never_moves_is_mapped_by_matching_every_scan(ring, tmp_path):
    from datasets.trajectory_io import read_tum
    from slam.map_pipeline import build_map

    scans, truth, _ = ring
    write_carmen_log(tmp_path / "frozen.clf", scans, np.tile([1.0, 2.0, 0.5], (len(scans), 1)))
    summary = build_map(tmp_path / "frozen.clf", tmp_path / "out")
    assert summary["warnings"] == [
        f"the odometry never moves over the {SCANS} scans (every pose at x 1.000 y 2.000 m): every scan matched "
        "from a constant-velocity guess, as without odometry"]
    est = read_tum(tmp_path / "out" / "trajectory.tum")
    assert np.allclose(est.positions_xyz[0, :2], [1.0, 2.0], atol=1e-6)  # still in the odometry's frame
    assert trajectory_error(from_matrix(est.poses), truth)["ate_rmse_m"] < 0.05
