"""orchard-navigate --sim --scenario S on a map of another seed's world (the ground-truth map of
orchard-sim --scenario waypoints --seed 3, while the loop's world is the configured seed's, 0).
Before, the robot drove by AMCL on the one map in the other world: 148 s, 'stuck', collided,
localisation RMSE 20.6 m, exit 0. Likewise a map in the odometry frame (orchard-map's of a simulated
bag: the world shifted by the robot's start), which ended 'stuck' at once with a footprint overlap
no map showed. Now the map is checked against the world before driving."""

import dataclasses

import pytest

from datasets.sim import ClosedLoopSim, scenario_config
from navigation.config import LocalisationConfig, NavigationConfig
from navigation.errors import NavigationError
from navigation.mission import Mission, Waypoint
from navigation.navigate_job import run_navigation
from navigation.sim_world import scenario_robot


@pytest.fixture(scope="module")
def seed3_map():
    return ClosedLoopSim(scenario_config("waypoints", seed=3)).ground_truth_map()


MISSION = Mission([Waypoint(2.0, 2.0, 0.0)], Waypoint(-3.0, 2.0, 0.0))


def test_a_map_of_another_seeds_world_is_refused_before_driving(seed3_map):
    with pytest.raises(NavigationError, match=r"^the map is not of the simulator's 'waypoints' world \(seed 0\): "
                                              r"2\d % of its occupied cells lie more than 0.3 m from that world's "
                                              r"obstacles \(a map of another seed\? the world's seed is "
                                              r"localisation.seed in --config\)$"):
        run_navigation(seed3_map, MISSION, NavigationConfig(), None, scenario="waypoints")


def test_a_map_in_the_odometry_frame_is_named_as_such(seed3_map):
    x0, y0 = seed3_map.origin_xy
    odom_map = dataclasses.replace(seed3_map, origin_xy=(x0 + 3.0, y0 - 2.0), frame="odom")  # start (-3, 2) at 0
    cfg = dataclasses.replace(NavigationConfig(), localisation=LocalisationConfig(seed=3))
    with pytest.raises(NavigationError, match=r"^the map is in the 'odom' frame, the simulator's 'waypoints' world in "
                                              r"'map': \d+ % of its occupied cells lie more than 0.3 m from that "
                                              r"world's obstacles \(orchard-map's map of a simulated bag is in the "
                                              r"odometry frame, the robot's start at the origin\)$"):
        run_navigation(odom_map, Mission([Waypoint(5.0, 0.0, 0.0)], Waypoint(0.0, 0.0, 0.0)), cfg, None,
                       scenario="waypoints")


def test_the_map_of_the_worlds_own_seed_passes_and_drives(seed3_map):
    from navigation.navigate_job import check_world

    check_world(seed3_map, scenario_robot("waypoints", (-3.0, 2.0), 0.0, 3), "waypoints", 3, 65)
    cfg = dataclasses.replace(NavigationConfig(), localisation=LocalisationConfig(seed=3))
    summary = run_navigation(seed3_map, MISSION, cfg, None, scenario="waypoints")
    assert summary["status"] == "completed" and not summary["collided"]
    assert summary["localisation_rmse_m"] < 0.05
