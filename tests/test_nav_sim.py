"""Closed loop with the simulator's own world (datasets.sim.ClosedLoopSim): LiDAR-band scans, slip, terrain,
wheel odometry with its drift; localised by AMCL on the scenario's map."""

import dataclasses

import pytest

from navigation.config import MissionConfig, NavigationConfig
from navigation.mission import Mission, Waypoint
from navigation.navigate_job import run_navigation


@pytest.fixture(scope="module")
def obstacles_map():
    from datasets.sim import ClosedLoopSim, scenario_config

    return ClosedLoopSim(scenario_config("obstacles")).ground_truth_map()  # without the temporary cylinder


def test_the_robot_drives_round_the_unmapped_cylinder_of_the_obstacles_scenario_and_stops_on_the_goal(obstacles_map):
    cfg = dataclasses.replace(NavigationConfig(), mission=MissionConfig(max_duration_s=60.0))
    mission = Mission([Waypoint(14.0, 6.0, 0.0)], Waypoint(3.0, 6.0, 0.0))  # the cylinder stands at (10, 6.2)
    summary = run_navigation(obstacles_map, mission, cfg, None, scenario="obstacles")
    assert summary["status"] == "completed"
    assert not summary["collided"]
    assert summary["closest_obstacle_m"] > 0.0
    assert summary["replans"] >= 2  # the cylinder was found by the scans and planned round
    stop = summary["waypoints"][0]
    assert abs(stop["lateral_m"]) < 0.05 and abs(stop["longitudinal_m"]) < 0.10 and abs(stop["heading_deg"]) < 2.0
    assert summary["localisation"] == "amcl"
    assert summary["localisation_rmse_m"] < 0.05 and summary["localisation_max_m"] < 0.12  # measured 0.030, 0.055
    assert summary["localisation_yaw_rmse_deg"] < 1.0
