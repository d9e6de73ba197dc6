"""orchard-localize on an orchard on a slope: each sweep is levelled on the base's tilt (from the
bag's IMU) before it is sliced, so the LiDAR 1.15 m up the robot is placed where it is, not
leaning with the robot. A 6 % / 3 % slope, seed 31, 20 s, from the true start."""

import numpy as np
import yaml

from slam.config import LocalizeConfig
from slam.localize_pipeline import run_localization


def sim_run(**overrides):
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 31, world={"ground": {"slope_x": 0.06, "slope_y": 0.03}}, **overrides)


def localise(run, out, level_sweeps=True):
    world = yaml.safe_load((run / "world.yaml").read_text())
    start = np.array([*world["start"]["xy_m"], world["start"]["yaw_rad"]])
    cfg = LocalizeConfig(level_sweeps=level_sweeps)
    return run_localization(run / "ground_truth_map.yaml", run / "bag", out, cfg, initial_pose=start,
                            ground_truth=run / "ground_truth.tum")


def test_sweeps_levelled_by_the_imu_localise_within_2_5_cm_on_a_slope(tmp_path):
    run = sim_run()
    levelled = localise(run, tmp_path / "levelled")
    assert levelled["levelling"] == "IMU /imu (/tf_static), 0.5 s windows"
    assert levelled["scans"] == levelled["matched"] == 200
    assert levelled["position_rmse_m"] <= 0.025       # measured 0.0134
    assert levelled["position_max_m"] <= 0.06         # measured 0.031
    tilted = localise(run, tmp_path / "tilted", level_sweeps=False)
    assert tilted["levelling"] == "off (level_sweeps: false)"
    assert tilted["position_rmse_m"] >= 0.07          # measured 0.1071: the slice leaned with the robot


def test_a_bag_without_an_imu_is_sliced_as_it_stands_and_says_so(tmp_path):
    run = sim_run(imu={"enabled": False})
    summary = localise(run, tmp_path)
    assert summary["levelling"] == "none (no IMU topic)"
    assert summary["scans"] == summary["matched"] == 200
