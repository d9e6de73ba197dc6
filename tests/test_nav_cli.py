import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from datasets.config import from_dict
from datasets.map_io import save_map
from datasets.pictures import colour_of
from navigation.config import NavigationConfig
from navigation.experiments import framed
from navigation.synthetic_maps import orchard_grid

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def orchard_map(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("map") / "orchard.yaml"
    save_map(framed(orchard_grid(20, 20)), path)  # unknown around the border wall, as a built map has
    return path


def run(*args):
    return subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True, timeout=120)


def test_orchard_plan_writes_the_path_the_plan_and_its_picture(orchard_map, tmp_path):
    out = tmp_path / "plan"
    res = run("orchard-plan", "--map", str(orchard_map), "--start", "2,2", "--goal", "18,18,1.57", "-o", str(out), "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert set(summary) >= {"nodes_expanded", "length_m", "time_s", "min_clearance_m", "smoothness_rad"}
    assert json.loads((out / "plan.json").read_text()) == summary
    rows = np.loadtxt(out / "path.csv", delimiter=",", skiprows=1)
    # the length reported is the written path's, and within 2 % of the straight diagonal (measured
    # 22.86 m against 22.63 m)
    assert summary["length_m"] == pytest.approx(np.hypot(*np.diff(rows[:, :2], axis=0).T).sum(), rel=1e-6)
    assert np.hypot(16, 16) <= summary["length_m"] < 1.02 * np.hypot(16, 16)
    assert (out / "path.csv").read_text().splitlines()[0] == "x,y,yaw"
    np.testing.assert_allclose(rows[0, :2], [2.0, 2.0], atol=1e-6)  # the asked ends, not their cells' centres
    np.testing.assert_allclose(rows[-1], [18.0, 18.0, 1.57], atol=1e-6)
    assert from_dict(NavigationConfig, yaml.safe_load((out / "config.yaml").read_text())) == NavigationConfig()
    assert json.loads((out / "summary.json").read_text()) == summary
    # plan.png: the 440 x 440 costmap at the picture module's whole-pixel scale (1000 // 440 = 2),
    # the path in the first planner colour from the start's pixel to the goal's (below the label
    # written in that colour in the top 40 rows), lethal trunks black.
    picture = cv2.imread(str(out / "plan.png"))
    assert picture is not None and picture.shape == (880, 880, 3)
    assert (picture == 0).all(axis=2).sum() > 1000
    rows_px, cols_px = np.nonzero((picture[40:] == (0, 0, 220)).all(axis=2))
    rows_px += 40
    px = (rows[[0, -1], :2] + 1.0) / 0.05 * 2  # origin (-1, -1), 0.05 m cells
    np.testing.assert_allclose([cols_px.min(), cols_px.max()], px[:, 0], atol=3)
    np.testing.assert_allclose([880 - rows_px.max(), 880 - rows_px.min()], px[:, 1], atol=3)


def test_a_goal_inside_a_tree_is_one_line_and_exit_status_1(orchard_map, tmp_path):
    res = run("orchard-plan", "--map", str(orchard_map), "--start", "2,2", "--goal", "5,4", "-o", str(tmp_path))
    assert res.returncode == 1
    assert res.stderr.strip().splitlines() == ["orchard-plan: error: goal (5.00, 4.00) lies in lethal obstacle (cost 254)"]


def test_bad_inputs_name_the_problem(orchard_map, tmp_path):
    res = run("orchard-plan", "--map", str(tmp_path / "none.yaml"), "--start", "2,2", "--goal", "3,3")
    assert res.returncode == 1 and len(res.stderr.strip().splitlines()) == 1 and "none.yaml" in res.stderr
    res = run("orchard-plan", "--map", str(orchard_map), "--start", "2;2", "--goal", "3,3")
    assert res.stderr.strip() == "orchard-plan: error: start must be X,Y[,YAW] in metres and radians, got '2;2'"
    res = run("orchard-plan", "--map", str(orchard_map), "--start", "2,2", "--goal", "3,3", "--planner", "rrt")
    assert res.returncode == 1 and "unknown planner 'rrt'" in res.stderr
    wp = tmp_path / "wp.yaml"
    wp.write_text("waypoints:\n  - {x: 1.0}\n")
    res = run("orchard-navigate", "--map", str(orchard_map), "--waypoints", str(wp), "--sim")
    assert res.stderr.strip() == f"orchard-navigate: error: {wp}: waypoint 0 lacks 'y'"
    res = run("orchard-navigate", "--map", str(orchard_map), "--waypoints", str(wp), "--sim", "--localisation", "slam")
    assert res.returncode == 1
    assert res.stderr.strip() == "orchard-navigate: error: --localisation must be one of amcl, ground-truth, got 'slam'"
    inside = tmp_path / "inside.yaml"
    inside.write_text("start: {x: 5.0, y: 4.0, yaw: 0.0}\nwaypoints:\n  - {x: 2.0, y: 2.0}\n")  # a trunk at (5, 4)
    res = run("orchard-navigate", "--map", str(orchard_map), "--waypoints", str(inside), "--sim", "-o", str(tmp_path / "n"))
    assert res.returncode == 1 and len(res.stderr.strip().splitlines()) == 1
    assert res.stderr.startswith("orchard-navigate: error: cannot start AMCL at the mission's start: initial pose (5.000, 4.000, 0.000) lies inside an obstacle")


def test_a_start_that_is_not_a_finite_number_is_named_as_such(orchard_map, tmp_path):
    # Before: numpy's "invalid value encountered in cast" and "start (nan, 2.00) lies outside the map".
    for text in ("nan,2", "2,2,inf", "1e400,2"):
        res = run("orchard-plan", "--map", str(orchard_map), "--start", text, "--goal", "3,3", "-o", str(tmp_path))
        assert res.returncode == 1
        assert res.stderr.strip() == f"orchard-plan: error: start must be X,Y[,YAW] in metres and radians, got '{text}'"


def test_a_start_far_beyond_the_map_is_named_outside_in_one_line(orchard_map, tmp_path):
    # Before: numpy's overflow and cast warnings, then the coordinate written out in 309 digits.
    res = run("orchard-plan", "--map", str(orchard_map), "--start", "1e308,2", "--goal", "3,3", "-o", str(tmp_path))
    assert res.returncode == 1
    assert res.stderr.strip() == ("orchard-plan: error: start (1e+308, 2.00) lies outside the map "
                                  "(x -1.00..21.00 m, y -1.00..21.00 m)")


def test_a_map_whose_origin_is_rotated_is_planned_on_with_one_warning_line(orchard_map, tmp_path):
    # Before: Python's warning format, the library file and line and the source line of the call.
    doc = yaml.safe_load(orchard_map.read_text())
    doc["origin"][2] = 0.5
    doc["image"] = str(orchard_map.with_suffix(".pgm"))
    rotated = tmp_path / "rotated.yaml"
    rotated.write_text(yaml.safe_dump(doc))
    res = run("orchard-plan", "--map", str(rotated), "--start", "2,2", "--goal", "18,18", "-o", str(tmp_path / "p"))
    assert res.returncode == 0, res.stderr
    assert res.stderr.strip().splitlines() == [
        f"orchard-plan: warning: map {rotated}: origin yaw 0.5 rad is ignored, as Nav2 ignores it"]


def test_orchard_navigate_refuses_a_waypoint_no_plan_can_reach_before_driving(orchard_map, tmp_path):
    # Before, the robot drove the waypoints ahead of it and the mission ended in no_path, exit 0.
    for waypoint, message in (
            ("{x: 5.0, y: 4.0}", "waypoint 1: (5.00, 4.00) lies in lethal obstacle and no free cell is within 0.50 m"),
            ("{x: 100.0, y: 2.0}", "waypoint 1: (100.00, 2.00) lies outside the map (x -1.00..21.00 m, y -1.00..21.00 m)")):
        wp = tmp_path / "wp.yaml"
        wp.write_text(f"start: {{x: 2.0, y: 2.0, yaw: 0.0}}\nwaypoints:\n  - {{x: 2.5, y: 10.0}}\n  - {waypoint}\n")
        res = run("orchard-navigate", "--map", str(orchard_map), "--waypoints", str(wp), "--sim", "-o", str(tmp_path / "n"))
        assert res.returncode == 1
        assert res.stderr.strip() == f"orchard-navigate: error: {message}"


def test_commands_answer_help_version_and_dump_config():
    for command in ("orchard-plan", "orchard-navigate"):
        assert run(command, "--help").returncode == 0
        assert run(command, "--version").stdout.startswith("orchard-slam ")
    dumped = run("orchard-plan", "--map", "x", "--start", "0,0", "--goal", "1,1", "--dump-config", "--planner", "astar").stdout
    assert "name: astar" in dumped and "inflation_radius_m: 0.6" in dumped


def test_orchard_navigate_drives_a_two_waypoint_mission_in_the_simulator(orchard_map, tmp_path):
    wp = tmp_path / "wp.yaml"
    wp.write_text("start: {x: 2.0, y: 2.0, yaw: 0.0}\nwaypoints:\n"
                  "  - {x: 2.5, y: 10.0, yaw: 1.5708, dwell_s: 1}\n  - {x: 10.0, y: 18.0, yaw: 0.0, dwell_s: 1}\n")
    out = tmp_path / "nav"
    res = run("orchard-navigate", "--map", str(orchard_map), "--waypoints", str(wp), "--sim", "-o", str(out), "--json")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["status"] == "completed" and summary["waypoints_reached"] == 2
    assert not summary["collided"]
    assert summary["localisation"] == "amcl"  # the default: from the simulated scans and wheel odometry
    assert summary["localisation_rmse_m"] < 0.05 and summary["localisation_max_m"] < 0.12
    for stop in summary["waypoints"]:
        assert abs(stop["lateral_m"]) < 0.05
        assert abs(stop["longitudinal_m"]) < 0.10
        assert abs(stop["heading_deg"]) < 2.0
    assert 0.6 < summary["mean_cruise_speed_mps"] <= 0.8
    assert json.loads((out / "summary.json").read_text()) == summary
    assert from_dict(NavigationConfig, yaml.safe_load((out / "config.yaml").read_text())) == NavigationConfig()
    # driven.csv: the robot ends on the last waypoint within the stop tolerances above, the estimate
    # stays within the reported worst localisation error, and the path is the driven length.
    driven = np.loadtxt(out / "driven.csv", delimiter=",", skiprows=1)
    assert abs(driven[-1, 1] - 10.0) < 0.10 and abs(driven[-1, 2] - 18.0) < 0.05
    assert np.hypot(*(driven[:, 4:6] - driven[:, 1:3]).T).max() <= summary["localisation_max_m"] + 1e-4
    assert np.hypot(*np.diff(driven[:, 1:3], axis=0).T).sum() == pytest.approx(summary["driven_length_m"], rel=0.01)
    # navigation.png: the top view of the framed map (square: max_side_px on each side), with the
    # first three plans (one per replan), the driven and the estimated paths in their own colours.
    top = cv2.imread(str(out / "navigation.png"))
    assert top is not None and top.shape[0] in (1000, 1001) and top.shape[1] in (1000, 1001)
    for label in range(min(3, summary["replans"]) + 2):
        assert (top == colour_of(label)).all(axis=2).sum() > 50, label
    # speed.png: plot_series' default 900 x 560 with the speed and command lines.
    speed = cv2.imread(str(out / "speed.png"))
    assert speed is not None and speed.shape == (560, 900, 3)
    assert all((speed == colour_of(i)).all(axis=2).sum() > 500 for i in (0, 1))
