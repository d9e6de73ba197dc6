"""orchard-navigate --sim with the robot started between two trees of a row of the simulator's
orchard, facing along the row, its waypoint in the next alley. Before, DWA turned it on the spot
until the heading error fell below 0.9 rad, then found no admissible arc out of the gap and the
mission ended 'stuck' after 10 s (11 of 18 such gaps of 1.2-1.7 m in orchard-rows; one more
collided). Now it first drives a short manoeuvre checked with its real footprint polygon
(navigation.escape), then the plan and DWA; a start that overlaps a trunk, or from which no
manoeuvre gets out, is refused with its line before anything drives. The same in a synthetic
orchard's 1.5 m gaps between round trunks (before: stuck there too)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from datasets.map_io import save_map
from navigation.config import MissionConfig, NavigationConfig
from navigation.costmaps import costmap_from_grid
from navigation.escape import FootprintChecker
from navigation.footprint import distance_to_cells_m, polygon, transform
from navigation.mission import Mission, Waypoint
from navigation.navigate_job import run_navigation

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def sim_and_map():
    from datasets.sim import ClosedLoopSim, scenario_config

    sim = ClosedLoopSim(scenario_config("orchard-rows"))
    return sim, sim.ground_truth_map()


def true_clearance_m(sim, true_poses: np.ndarray) -> np.ndarray:
    """Per logged step (K, 3) true pose: the exact clearance (m) of the footprint polygon from the
    squares of the simulator's obstacle band cells, the world its collisions are scored on (K,).
    (`ClosedLoopSim.footprint_clearance_m` reads 0 within about a cell of an obstacle.)"""
    truth = costmap_from_grid(sim.ground_truth_map(include_temporary=True))
    return FootprintChecker(truth, NavigationConfig().footprint, 1.0, lethal_only=True).clearance_m(true_poses)[0]


# Gaps of row 1 (y = 4) and row 0 (y = 0) of the orchard-rows world, 1.45-1.55 m wide across the
# obstacle band (trunks and low canopy lobes), that ended 'stuck' before.
@pytest.mark.parametrize("start_xy, waypoint_xy", [((1.75, 4.0), (5.75, 6.0)), ((6.18, 0.0), (10.18, 2.0)),
                                                   ((21.28, 0.0), (25.28, 2.0))])
def test_a_robot_started_in_a_row_gap_turns_out_of_it_and_reaches_the_waypoint_in_the_next_alley(
        sim_and_map, tmp_path, start_xy, waypoint_xy):
    sim, grid = sim_and_map
    cfg = NavigationConfig(mission=MissionConfig(max_duration_s=60.0))
    mission = Mission([Waypoint(*waypoint_xy, 0.0)], Waypoint(*start_xy, 0.0))
    summary = run_navigation(grid, mission, cfg, tmp_path, scenario="orchard-rows")
    assert summary["status"] == "completed", summary["reason"]
    assert len(summary["escapes"]) == 1 and summary["escapes"][0]["waypoint"] == 0
    assert summary["escapes"][0]["clearance_m"] >= 0.06  # planned on the map
    assert not summary["collided"]
    stop = summary["waypoints"][0]
    assert abs(stop["lateral_m"]) < 0.05 and abs(stop["longitudinal_m"]) < 0.05 and abs(stop["heading_deg"]) < 2.0
    driven = np.loadtxt(tmp_path / "driven.csv", delimiter=",", skiprows=1)
    assert true_clearance_m(sim, driven[:, 1:4]).min() > 0.0  # measured 0.127, 0.046, 0.090 m


@pytest.fixture(scope="module")
def orchard_map(sim_and_map, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("map") / "orchard.yaml"
    save_map(sim_and_map[1], path)
    return path


def navigate(orchard_map, tmp_path, start):
    wp = tmp_path / "wp.yaml"
    wp.write_text(f"start: {start}\nwaypoints:\n  - {{x: 17.95, y: 10.0, yaw: 0.0}}\n")
    return subprocess.run([str(BIN / "orchard-navigate"), "--map", str(orchard_map), "--waypoints", str(wp), "--sim",
                           "--scenario", "orchard-rows", "-o", str(tmp_path / "nav")], capture_output=True, text=True, timeout=300)


def test_a_start_boxed_in_by_canopy_lobes_is_refused_with_why_before_driving(orchard_map, tmp_path):
    # Row 2's gap at x 13.3-14.6 m is a 1.35 m channel across the row: turning needs 1.37 m.
    res = navigate(orchard_map, tmp_path, "{x: 13.95, y: 8.0, yaw: 0.0}")
    assert res.returncode == 1
    assert res.stderr.strip() == (
        "orchard-navigate: error: the mission's start (13.95, 8.00, yaw 0 deg): boxed in: no turn on the spot or "
        "manoeuvre of turns and straight moves within 2.0 m (60 moves) gets it out to face the path with 0.06 m "
        "clearance on the way (turning on the spot needs 0.69 m round the centre; the nearest obstacle cell is 0.66 m from it)")
    assert not (tmp_path / "nav" / "summary.json").exists()


def test_a_start_whose_footprint_overlaps_a_trunk_is_refused_naming_the_cell(orchard_map, tmp_path):
    res = navigate(orchard_map, tmp_path, "{x: 2.2, y: 4.08, yaw: 0.0}")  # centre 0.48 m from the trunk at (2.68, 4.08)
    assert res.returncode == 1
    assert res.stderr.strip() == ("orchard-navigate: error: the mission's start (2.20, 4.08, yaw 0 deg): the robot's "
                                  "footprint there overlaps the obstacle cell at (2.62, 3.98)")


def test_the_footprint_check_takes_every_heading_at_once_and_matches_the_polygon_distance(sim_and_map):
    costmap = costmap_from_grid(sim_and_map[1])
    footprint = NavigationConfig().footprint
    poses = np.column_stack([np.full(72, 1.75), np.full(72, 4.0), np.linspace(-np.pi, np.pi, 72, endpoint=False)])
    got, _ = FootprintChecker(costmap, footprint, 0.3).clearance_m(poses)
    rows, cols = np.nonzero(costmap.distance_m <= 1e-6)
    cells = costmap.grid_to_world(np.column_stack([rows, cols]))
    cells = cells[np.hypot(*(cells - [1.75, 4.0]).T) < 2.0]
    want = [min(distance_to_cells_m(transform(polygon(footprint), p), cells, 0.025).min(), 0.3) for p in poses]
    np.testing.assert_allclose(got, want, atol=1e-9)
    assert 0.10 < got.min() < 0.13 and got.max() == pytest.approx(0.3)  # turning there keeps about 0.11 m


@pytest.mark.parametrize("start_xy", [(6.0, 4.0), (12.0, 8.0)])
def test_a_robot_in_a_1_5_m_gap_of_round_trunks_turns_on_the_spot_and_keeps_its_clearance(start_xy):
    from navigation.drive_clearance import ClearanceTrack
    from navigation.experiments import framed
    from navigation.map_world import MapWorld
    from navigation.synthetic_maps import orchard_grid

    grid = framed(orchard_grid(20, 20, jitter_m=0.0))  # trunks of 0.25 m radius every 2 m: gaps of 1.5 m
    cfg = NavigationConfig(mission=MissionConfig(max_duration_s=60.0))
    track = ClearanceTrack(MapWorld(grid, cfg.costmap.occupied_threshold, seed=0))
    x, y = start_xy
    summary = run_navigation(grid, Mission([Waypoint(x + 3.0, y + 2.0, 0.0)], Waypoint(x, y, 0.0)), cfg, None, world=track)
    assert summary["status"] == "completed", summary["reason"]  # before: stuck
    assert [e["segments"] for e in summary["escapes"]] == [1] and not summary["collided"]
    assert abs(summary["escapes"][0]["turned_deg"] - 60.0) < 1e-6  # a turn on the spot, to face the path
    assert track.figures()["exact_clearance_min_m"] == pytest.approx(0.125, abs=0.01)  # 1.0 - 0.25 - 0.625 m turning
    stop = summary["waypoints"][0]
    assert abs(stop["lateral_m"]) < 0.03 and abs(stop["longitudinal_m"]) < 0.03 and abs(stop["heading_deg"]) < 2.0


def plan(orchard_map, tmp_path, start):
    return subprocess.run([str(BIN / "orchard-plan"), "--map", str(orchard_map), "--start", start, "--goal", "5.75,6.0",
                           "-o", str(tmp_path / "plan"), "--json"], capture_output=True, text=True, timeout=300)


def test_orchard_plan_from_a_row_gap_with_a_yaw_begins_with_the_manoeuvre_out(orchard_map, tmp_path):
    import json

    res = plan(orchard_map, tmp_path, "1.75,4.0,0")
    assert res.returncode == 0, res.stderr
    escape = json.loads(res.stdout)["escape"]
    assert escape["segments"] >= 1 and escape["clearance_m"] >= 0.06 and escape["moved_m"] <= 0.2
    rows = np.loadtxt(tmp_path / "plan" / "path.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[0], [1.75, 4.0, 0.0])  # the start as given, then the turn on the spot
    np.testing.assert_allclose(rows[1, :2], [1.75, 4.0])
    assert abs(rows[escape["segments"], 2] - escape["end"][2]) < 1e-6
    # Without the yaw the start is a point, planned from as before.
    res = plan(orchard_map, tmp_path, "1.75,4.0")
    assert res.returncode == 0 and "escape" not in json.loads(res.stdout)


def test_orchard_plan_refuses_a_boxed_in_start_with_the_same_line(orchard_map, tmp_path):
    res = plan(orchard_map, tmp_path, "13.95,8.0,0")
    assert res.returncode == 1
    assert res.stderr.strip() == (
        "orchard-plan: error: start (13.95, 8.00, yaw 0 deg): boxed in: no turn on the spot or manoeuvre of turns and "
        "straight moves within 2.0 m (60 moves) gets it out to face the path with 0.06 m clearance on the way "
        "(turning on the spot needs 0.69 m round the centre; the nearest obstacle cell is 0.66 m from it)")


def test_orchard_plan_names_a_start_inside_a_trunk_as_before_with_or_without_a_yaw(orchard_map, tmp_path):
    for start in ("2.68,4.08,0", "2.68,4.08"):
        res = plan(orchard_map, tmp_path, start)
        assert res.returncode == 1
        assert res.stderr.strip() == "orchard-plan: error: start (2.68, 4.08) lies in lethal obstacle (cost 254)"


def test_the_controller_the_live_node_drives_escapes_first_and_ends_stuck_at_once_where_boxed_in(sim_and_map):
    from navigation.controller import WaypointController

    controller = WaypointController(sim_and_map[1], NavigationConfig())
    controller.start(Waypoint(5.75, 6.0, 0.0), 0)
    step = controller.step(0.0, np.array([1.75, 4.0, 0.0]), (0.0, 0.0))
    assert step.mode == "escape" and step.outcome is None and step.v_mps == 0.0 and step.omega_radps > 0.0
    assert len(controller.escapes) == 1
    controller.start(Waypoint(17.95, 10.0, 0.0), 1)
    step = controller.step(1.0, np.array([13.95, 8.0, 0.0]), (0.0, 0.0))
    assert step.outcome == "stuck" and (step.v_mps, step.omega_radps) == (0.0, 0.0)
    assert controller.reason.startswith("waypoint 1: the robot at (13.95, 8.00, yaw 0 deg): boxed in: no turn on the spot")


@pytest.mark.parametrize("start_x", [6.15, 6.2])
def test_a_start_the_map_check_passes_by_less_than_a_cell_is_not_stuck_by_the_first_scan(start_x):
    """A robot in a synthetic 1.5 m gap, 0.05-0.1 m short of the trunk ahead (7.0, 4.0): the map check
    passes, but the first scan's returns on the trunk land in the cell beyond the map's, so the
    manoeuvre planned on the obstacle layer found the footprint overlapping (6.73, 3.88) (6.20) or
    boxed in (6.15) and the mission ended 'stuck' at once. Marks beside a mapped obstacle are now
    left out of the manoeuvre's costmap."""
    from navigation.drive_clearance import ClearanceTrack
    from navigation.experiments import framed
    from navigation.map_world import MapWorld
    from navigation.synthetic_maps import orchard_grid

    grid = framed(orchard_grid(20, 20, jitter_m=0.0))
    cfg = NavigationConfig(mission=MissionConfig(max_duration_s=60.0))
    track = ClearanceTrack(MapWorld(grid, cfg.costmap.occupied_threshold, seed=0))
    summary = run_navigation(grid, Mission([Waypoint(start_x + 3.0, 6.0, 0.0)], Waypoint(start_x, 4.0, 0.0)), cfg, None,
                             world=track)
    assert summary["status"] == "completed", summary["reason"]
    assert len(summary["escapes"]) == 1 and not summary["collided"]
    assert track.figures()["exact_clearance_min_m"] > 0.02


def test_the_manoeuvres_costmap_keeps_marks_apart_from_the_map_and_drops_those_beside_it():
    from navigation.costmap import LETHAL
    from navigation.costmaps import LayeredCostmap
    from navigation.experiments import framed
    from navigation.synthetic_maps import orchard_grid

    cfg = NavigationConfig()
    layered = LayeredCostmap(framed(orchard_grid(20, 20, jitter_m=0.0)), cfg.costmap, cfg.footprint)
    beside, apart = np.array([6.725, 4.025]), np.array([9.025, 6.025])  # left of the trunk at (7, 4); a lane
    for xy in (beside, apart):
        rc = layered.global_costmap().world_to_grid(xy)
        layered.obstacles.marks[rc[0], rc[1]] = True
    full, surface = layered.global_costmap(), layered.surface_costmap()
    assert full.cost_at(beside[None])[0] == LETHAL and full.cost_at(apart[None])[0] == LETHAL
    assert surface.cost_at(beside[None])[0] != LETHAL and surface.cost_at(apart[None])[0] == LETHAL
