"""The closed loop's simulated scans are sliced as offline orchard-localize slices a bag's sweeps
(mapping.scan_slice) and levelled on the base's tilt (slam.base_tilt): on a 6 %/3 % slope AMCL
tracks the robot as on level ground; on level ground levelling changes nothing."""

import dataclasses

import numpy as np
import pytest

from datasets.sim import ClosedLoopSim, scenario_config
from navigation.closed_loop import run_mission
from navigation.config import MissionConfig, NavigationConfig
from navigation.localisation import AmclLocaliser
from navigation.mission import Waypoint
from navigation.sim_world import SimRobot

START = (-3.0, 2.0, 0.0)


def sim_on(**ground) -> ClosedLoopSim:
    cfg = scenario_config("waypoints", seed=0)
    world = dataclasses.replace(cfg.world, ground=dataclasses.replace(cfg.world.ground, **ground))
    return ClosedLoopSim(dataclasses.replace(cfg, world=world), start_xy=START[:2], start_yaw_rad=START[2])


def drive_on_the_slope(level_sweeps: bool) -> dict:
    sim = sim_on(slope_x=0.06, slope_y=0.03)
    grid = sim.ground_truth_map()
    cfg = dataclasses.replace(NavigationConfig(), mission=MissionConfig(max_duration_s=60.0))
    summary, _ = run_mission(grid, [Waypoint(10.0, 2.0, 0.0)], SimRobot(sim, level_sweeps),
                             AmclLocaliser(grid, np.array(START)), cfg)
    return summary


@pytest.mark.parametrize("level_sweeps, rmse_range_m", [(True, (0.0, 0.04)), (False, (0.07, 1.0))])
def test_on_a_steep_slope_levelled_scans_track_the_robot_and_unlevelled_ones_lean_off(level_sweeps, rmse_range_m):
    summary = drive_on_the_slope(level_sweeps)   # 13 m up a 6 % / 3 % slope, LiDAR 0.8 m up
    assert summary["status"] == "completed" and not summary["collided"]
    lo, hi = rmse_range_m
    assert lo <= summary["localisation_rmse_m"] <= hi   # measured 0.0231 levelled, 0.1015 not
    if level_sweeps:
        assert summary["localisation_max_m"] < 0.07     # measured 0.038 (0.146 not levelled)
        stop = summary["waypoints"][0]
        assert abs(stop["lateral_m"]) < 0.05 and abs(stop["longitudinal_m"]) < 0.05


def test_on_level_ground_the_levelled_scan_is_the_unlevelled_one():
    flat = dict(slope_x=0.0, slope_y=0.0, undulation_amplitude_m=0.0, bump_count_per_100m2=0.0)
    (levelled, T_a), (as_stands, T_b) = SimRobot(sim_on(**flat), True).scan(), SimRobot(sim_on(**flat), False).scan()
    assert np.array_equal(levelled.ranges_m, as_stands.ranges_m) and np.array_equal(T_a, T_b)
    assert np.isfinite(levelled.ranges_m).sum() > 100


def test_on_a_tilted_base_the_slice_is_turned_onto_the_vertical():
    robot = SimRobot(sim_on(slope_x=0.06, slope_y=0.03), True)
    up_base = robot.sim.pose()[2, :3]
    assert np.degrees(np.arccos(up_base[2])) > 3.0   # the base stands 3.8 deg off the vertical
    scan, T_base_slice = robot.scan()
    # The slice's origin: the LiDAR's place turned into the level frame (x, y only).
    from slam.base_tilt import level_rotation

    lidar_level = level_rotation(up_base[None])[0] @ robot.sim.mounts["lidar_link"][:3, 3]
    assert np.allclose(T_base_slice[:2, 3], lidar_level[:2], atol=1e-12)
    assert abs(T_base_slice[0, 3] - robot.sim.mounts["lidar_link"][0, 3]) > 0.01   # 0.8 m up leans > 1 cm
