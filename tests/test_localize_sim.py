"""`run_localization` on simulated orchard bags: the 16-beam LiDAR sliced to a scan, wheel odometry
with its scale and track-width errors, the simulator's ground-truth map (frame "map").

Three worlds (seeds 0, 1, 2: trees placed, jittered and missing differently), 30 s each: the
first alley at up to 0.8 m/s after 2 s standing still.
"""

import json

import numpy as np
import pytest
import yaml

from datasets.trajectory_io import read_tum
from slam.localize_outputs import planar
from slam.localize_pipeline import run_localization

SEEDS = (0, 1, 2)


def sim_run(seed):
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 30.0, seed)


def start_pose(run) -> np.ndarray:
    """The true start, 0.3 m and 5 deg off."""
    world = yaml.safe_load((run / "world.yaml").read_text())
    x, y = world["start"]["xy_m"]
    off = 0.3 / np.sqrt(2.0)
    return np.array([x + off, y - off, world["start"]["yaw_rad"] + np.radians(5.0)])


@pytest.mark.parametrize("seed", SEEDS)
def test_tracking_from_a_start_0_3_m_and_5_deg_off_stays_within_5_cm(seed, tmp_path):
    run = sim_run(seed)
    summary = run_localization(run / "ground_truth_map.yaml", run / "bag", tmp_path, initial_pose=start_pose(run),
                               ground_truth=run / "ground_truth.tum")
    assert summary["scans"] == 300 and summary["scans"] == summary["matched"]
    assert summary["scans"] == summary["matched"]
    assert summary["converged_after_s"] is not None and summary["converged_after_s"] < 3.0
    assert summary["position_rmse_m"] <= 0.05
    assert summary["yaw_rmse_deg"] <= 1.0
    assert summary["position_max_m"] <= 0.25
    assert json.loads((tmp_path / "summary.json").read_text())["position_rmse_m"] == summary["position_rmse_m"]


def test_the_first_estimate_is_already_closer_than_the_start_it_was_given(tmp_path):
    run = sim_run(0)
    run_localization(run / "ground_truth_map.yaml", run / "bag", tmp_path, initial_pose=start_pose(run), end_s=1.0)
    first = planar(read_tum(tmp_path / "trajectory.tum").poses[0])
    truth = planar(read_tum(run / "ground_truth.tum").poses[0])
    assert np.hypot(*(first[:2] - truth[:2])) < 0.15


def test_global_localisation_converges_in_an_orchard_and_stays_within_8_cm(tmp_path):
    run = sim_run(1)
    summary = run_localization(run / "ground_truth_map.yaml", run / "bag", tmp_path,
                               ground_truth=run / "ground_truth.tum")
    assert summary["start"] == "global"
    assert summary["within_bound_after_driving_s"] is not None and summary["within_bound_after_driving_s"] <= 20.0
    assert summary["position_rmse_within_bound_m"] <= 0.08
