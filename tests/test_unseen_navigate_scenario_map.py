"""orchard-navigate --sim --scenario S on a map of another seed's world (the ground-truth map of
orchard-sim --scenario waypoints --seed 3, while the loop's world is the configured seed's, 0).
Before, the robot drove by AMCL on the one map in the other world: 148 s, 'stuck', collided,
localisation RMSE 20.6 m, exit 0. Likewise a map in the odometry frame (orchard-map's of a simulated
bag: the world shifted by the robot's start), which ended 'stuck' at once with a footprint overlap
no map showed. Now the map is checked against the world before driving, and a map in the odometry
frame is placed in the world at the run's start (given, or read from the run's world.yaml beside
the bag its orchard-map run read); before, it was refused."""

import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from datasets.sim import ClosedLoopSim, scenario_config
from navigation.config import LocalisationConfig, NavigationConfig
from navigation.errors import NavigationError
from navigation.mission import Mission, Waypoint
from navigation.navigate_job import run_navigation
from navigation.sim_world import scenario_robot

BIN = Path(sys.executable).parent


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
                                              r"odometry frame, the robot's start at the origin\): give that start "
                                              r"with --map-in-world X,Y,YAW \(T_map_odom_at_start in the simulated "
                                              r"run's world.yaml\)$"):
        run_navigation(odom_map, Mission([Waypoint(5.0, 0.0, 0.0)], Waypoint(0.0, 0.0, 0.0)), cfg, None,
                       scenario="waypoints")


def test_the_map_of_the_worlds_own_seed_passes_and_drives(seed3_map):
    from navigation.navigate_job import check_world

    check_world(seed3_map, scenario_robot("waypoints", (-3.0, 2.0), 0.0, 3), "waypoints", 3, 65)
    cfg = dataclasses.replace(NavigationConfig(), localisation=LocalisationConfig(seed=3))
    summary = run_navigation(seed3_map, MISSION, cfg, None, scenario="waypoints")
    assert summary["status"] == "completed" and not summary["collided"]
    assert summary["localisation_rmse_m"] < 0.05


def odom_map_of(seed3_map):
    """The seed-3 ground-truth map in the odometry frame of a run started at (-3, 2, yaw 0)."""
    x0, y0 = seed3_map.origin_xy
    return dataclasses.replace(seed3_map, origin_xy=(x0 + 3.0, y0 - 2.0), frame="odom")


def test_a_map_in_the_odometry_frame_placed_at_the_runs_start_drives(seed3_map):
    cfg = dataclasses.replace(NavigationConfig(), localisation=LocalisationConfig(seed=3))
    summary = run_navigation(odom_map_of(seed3_map), Mission([Waypoint(5.0, 0.0, 0.0)], Waypoint(0.0, 0.0, 0.0)), cfg,
                             None, scenario="waypoints", map_in_world=(-3.0, 2.0, 0.0))
    assert summary["status"] == "completed" and not summary["collided"]  # before: refused
    assert summary["localisation_rmse_m"] < 0.05  # the estimate and the truth both in the map's frame
    assert abs(summary["waypoints"][0]["lateral_m"]) < 0.05


def test_the_framed_robot_reads_the_world_in_the_maps_frame():
    from navigation.localisation import compose
    from navigation.world_frame import WorldFramedRobot

    robot = scenario_robot("waypoints", (-3.0, 2.0), 0.3, 0)
    placed = np.array([-3.5, 1.0, 0.7])
    framed = WorldFramedRobot(robot, placed)
    np.testing.assert_allclose(compose(placed, framed.true_pose()), robot.true_pose(), atol=1e-12)
    points = np.array([[0.0, 0.0], [2.0, -1.0], [5.0, 3.0]])
    world = np.array([compose(placed, np.array([x, y, 0.0]))[:2] for x, y in points])
    np.testing.assert_allclose(framed.truth_distance(points), robot.truth_distance(world), atol=1e-12)


@pytest.fixture(scope="module")
def odom_map_run(seed3_map, tmp_path_factory):
    """An orchard-map results folder of a simulated run's bag (summary.json's input) whose map is in
    odom, and the run's world.yaml beside its bag folder (start (-3, 2, yaw 0), waypoints seed 3)."""
    from datasets.map_io import save_map

    root = tmp_path_factory.mktemp("odom-run")
    (root / "sim" / "bag").mkdir(parents=True)
    (root / "sim" / "world.yaml").write_text(
        "scenario: waypoints\nseed: 3\nframe: map\nT_map_odom_at_start:\n- [1.0, 0.0, 0.0, -3.0]\n"
        "- [0.0, 1.0, 0.0, 2.0]\n- [0.0, 0.0, 1.0, 0.0]\n- [0.0, 0.0, 0.0, 1.0]\n")
    (root / "map").mkdir()
    save_map(odom_map_of(seed3_map), root / "map" / "map.yaml")
    (root / "map" / "summary.json").write_text(json.dumps({"command": "orchard-map", "input": str(root / "sim" / "bag"),
                                                           "frame": "odom"}))
    (root / "wp.yaml").write_text("start: {x: 0.0, y: 0.0, yaw: 0.0}\nwaypoints:\n  - {x: 5.0, y: 0.0, yaw: 0.0}\n")
    (root / "seed3.yaml").write_text("localisation:\n  seed: 3\n")
    return root


def navigate_cli(root, tmp_path, *extra):
    return subprocess.run([str(BIN / "orchard-navigate"), "--map", str(root / "map" / "map.yaml"), "--waypoints",
                           str(root / "wp.yaml"), "--sim", "--scenario", "waypoints", "-o", str(tmp_path / "nav"),
                           "--json", *extra], capture_output=True, text=True, timeout=300)


def test_orchard_navigate_places_an_odom_map_at_its_runs_start_from_world_yaml(odom_map_run, tmp_path):
    res = navigate_cli(odom_map_run, tmp_path, "--config", str(odom_map_run / "seed3.yaml"))
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip().splitlines()[-1] == (
        f"orchard-navigate: note: the map's 'odom' frame is placed in the 'waypoints' world at its run's start "
        f"(-3.000, 2.000, yaw 0.0000), T_map_odom_at_start of {odom_map_run / 'sim' / 'world.yaml'}")
    summary = json.loads(res.stdout)
    assert summary["status"] == "completed" and summary["map_in_world"]["pose"] == [-3.0, 2.0, 0.0]


def test_an_odom_map_of_a_run_of_another_seed_names_both_worlds(odom_map_run, tmp_path):
    res = navigate_cli(odom_map_run, tmp_path)
    assert res.returncode == 1
    assert res.stderr.strip() == (
        f"orchard-navigate: error: the map was built from a simulated run of the 'waypoints' world, seed 3 "
        f"({odom_map_run / 'sim' / 'world.yaml'}); the loop's world is 'waypoints', seed 0 (--scenario, "
        f"localisation.seed in --config)")
    assert not (tmp_path / "nav").exists()


@pytest.mark.parametrize("extra, line", [
    (["--live"], "orchard-navigate: error: --live drives a robot over Zenoh: --map-in-world places the map in a --sim world"),
    (["--sim"], "orchard-navigate: error: --map-in-world places the map in the --scenario world: give --scenario too")])
def test_map_in_world_outside_a_scenario_is_refused_in_one_line(odom_map_run, tmp_path, extra, line):
    res = subprocess.run([str(BIN / "orchard-navigate"), "--map", str(odom_map_run / "map" / "map.yaml"), "--waypoints",
                          str(odom_map_run / "wp.yaml"), "--map-in-world", "-3,2,0", *extra, "-o", str(tmp_path / "nav")],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1 and res.stderr.strip() == line
    assert not (tmp_path / "nav").exists()


def test_an_odom_map_of_a_run_of_another_block_names_its_settings(odom_map_run, tmp_path):
    import shutil

    root = tmp_path / "run"
    shutil.copytree(odom_map_run, root)
    world = root / "sim" / "world.yaml"
    world.write_text(world.read_text() + "settings:\n  rows: 3\n  row_length_m: 6.0\n")
    (root / "map" / "summary.json").write_text(json.dumps({"input": str(root / "sim" / "bag"), "frame": "odom"}))
    res = navigate_cli(root, tmp_path, "--config", str(root / "seed3.yaml"))
    assert res.returncode == 1
    assert res.stderr.strip() == (
        f"orchard-navigate: error: the map was built from a simulated run of another 'waypoints' block ({world}): its "
        f"world settings rows 3 (4), row_length_m 6.0 (30.0) are not the scenario's (in parentheses), whose world the "
        f"loop drives")
