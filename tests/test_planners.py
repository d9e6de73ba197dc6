import math

import numpy as np
import pytest

from datasets.records import OccupancyGrid
from navigation.config import CostmapConfig, PlannerConfig
from navigation.costmap import INSCRIBED
from navigation.costmaps import costmap_from_grid
from navigation.errors import GoalOccupied, GoalOutsideMap, NoPathFound, StartOccupied, StartOutsideMap, UnknownPlanner
from navigation.planners import GlobalPlanner, plan_path
from navigation.planners.heuristics import weight_floored, weight_printed
from navigation.planners.postprocess import densify
from navigation.synthetic_maps import maze_grid, orchard_grid

RAW = PlannerConfig(cost_penalty=0.0, clearance_margin_m=0.0, shortcut=False, smooth=False)


def open_costmap(n=60):
    return costmap_from_grid(OccupancyGrid(np.zeros((n, n), np.int8), 0.1), CostmapConfig(resolution_m=0.1, inflation_radius_m=0.0))


@pytest.mark.parametrize("name", ["dijkstra", "astar"])
def test_the_grid_path_length_equals_the_octile_optimum_on_an_open_grid(name):
    cm = open_costmap()
    plan = plan_path(cm, (0.55, 0.55), (4.55, 2.55), RAW, name)  # 40 x 20 cells
    assert plan.raw_length_m == pytest.approx(0.1 * (20 * math.sqrt(2) + 20), rel=1e-9)
    assert plan.cost_m == pytest.approx(plan.raw_length_m, rel=1e-9)  # no cost penalty: cost is length


def test_a_star_finds_the_dijkstra_optimum_on_a_maze_and_expands_fewer_nodes():
    cm = costmap_from_grid(maze_grid(12, seed=3), CostmapConfig(resolution_m=0.25))
    dij = plan_path(cm, (1.5, 1.5), (23.0, 23.0), RAW, "dijkstra")
    ast = plan_path(cm, (1.5, 1.5), (23.0, 23.0), RAW, "astar")
    assert ast.raw_length_m == pytest.approx(dij.raw_length_m, rel=1e-6)
    assert ast.nodes_expanded < dij.nodes_expanded


@pytest.mark.parametrize("name", ["improved-astar-printed", "improved-astar-text"])
def test_both_readings_of_the_adaptive_weight_stay_within_their_1_5_bound_of_the_optimum(name):
    cm = costmap_from_grid(maze_grid(12, seed=3), CostmapConfig(resolution_m=0.25))
    dij = plan_path(cm, (1.5, 1.5), (23.0, 23.0), RAW, "dijkstra")
    imp = plan_path(cm, (1.5, 1.5), (23.0, 23.0), RAW, name)
    assert dij.raw_length_m <= imp.raw_length_m <= 1.5 * dij.raw_length_m
    assert imp.raw_length_m <= 1.05 * dij.raw_length_m  # measured: within 1 % on this maze


def test_the_default_improved_planner_floors_the_printed_weight_at_one():
    x = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    assert weight_floored(x) == pytest.approx([1.5, weight_printed(0.25), 1.0, 1.0, 1.0])
    assert weight_printed(0.25) == pytest.approx(0.5 + math.cos(math.pi / 8) ** 2)


def test_the_default_improved_planner_expands_fewer_nodes_than_a_star_and_the_printed_reading_on_a_large_maze():
    cm = costmap_from_grid(maze_grid(40, seed=1), CostmapConfig(resolution_m=0.25))
    start, goal = (1.5, 1.5), (79.0, 79.0)
    ast = plan_path(cm, start, goal, RAW, "astar")
    imp = plan_path(cm, start, goal, RAW, "improved-astar")
    printed = plan_path(cm, start, goal, RAW, "improved-astar-printed")
    assert imp.nodes_expanded < 0.8 * ast.nodes_expanded  # measured 0.73x (printed 0.86x)
    assert imp.nodes_expanded < printed.nodes_expanded
    assert imp.raw_length_m <= 1.05 * ast.raw_length_m  # measured 0.9 % longer


@pytest.fixture(scope="module")
def sim_orchard_costmap():
    """A 1540 x 480-cell ground-truth map of a simulated 3-row orchard (61 m rows, 6 m headlands)."""
    from datasets.sim.config import GtMapConfig, WorldConfig
    from datasets.sim.gt_map import ground_truth_map
    from datasets.sim.world import World

    grid = ground_truth_map(World(WorldConfig(rows=3, row_length_m=61.0, headland_m=6.0), seed=0), GtMapConfig())
    assert grid.shape == (480, 1540)
    return costmap_from_grid(grid)


def synthetic_orchard_costmap():
    """A 1540 x 480-cell synthetic orchard: five rows of trunks 2 m apart, 4 m between rows."""
    return costmap_from_grid(orchard_grid(77.0, 24.0, tree_spacing_m=2.0, trunk_radius_m=0.25))


@pytest.mark.parametrize("where, start, goal, measured", [
    ("sim", (2.0, 2.0), (40.0, 10.0), "0.39x A*, cost +0.4 % (the printed reading 0.96x)"),
    ("synthetic", (7.0, 2.0), (45.0, 10.0), "0.41x A*, cost +0.3 % (the printed reading 0.70x)"),
], ids=["sim", "synthetic"])
def test_across_orchard_lanes_the_improved_planner_expands_at_most_0_85x_a_stars_nodes_within_5_percent_of_the_optimum(
        sim_orchard_costmap, where, start, goal, measured):
    cm = sim_orchard_costmap if where == "sim" else synthetic_orchard_costmap()
    plans = {n: plan_path(cm, start, goal, name=n) for n in ("dijkstra", "astar", "improved-astar")}
    imp, ast, dij = plans["improved-astar"], plans["astar"], plans["dijkstra"]
    assert imp.nodes_expanded <= 0.85 * ast.nodes_expanded, measured
    assert imp.cost_m <= 1.05 * dij.cost_m, measured
    assert imp.length_m <= 1.05 * dij.length_m
    assert ast.cost_m == pytest.approx(dij.cost_m, rel=1e-9)


def test_shortcut_and_smoothing_never_enter_inscribed_cells_and_shorten_the_path():
    cm = costmap_from_grid(orchard_grid(20, 20))
    plan = plan_path(cm, (2.0, 2.0), (18.0, 18.0), PlannerConfig(), "astar")
    dense = densify(plan.path_xy, 0.005)
    assert (cm.cost_at(dense) < INSCRIBED).all()
    assert plan.length_m < plan.raw_length_m
    assert plan.min_clearance_m > 0.375 + 0.15 - 0.05
    raw = plan_path(cm, (2.0, 2.0), (18.0, 18.0), PlannerConfig(shortcut=False, smooth=False), "astar")
    assert plan.smoothness_rad < 0.25 * raw.smoothness_rad  # measured 5.4 rad against 33.8 for the grid path


def test_plans_report_their_figures():
    cm = costmap_from_grid(orchard_grid(20, 20))
    summary = plan_path(cm, (2.0, 2.0), (18.0, 18.0)).summary()
    assert set(summary) >= {"nodes_expanded", "length_m", "time_s", "min_clearance_m", "smoothness_rad"}
    # The rows leave an almost straight diagonal: measured 0.9 % longer than the straight line.
    assert math.hypot(16, 16) <= summary["length_m"] <= 1.02 * math.hypot(16, 16)
    assert summary["raw_length_m"] > summary["length_m"]
    assert summary["n_poses"] >= 2 and summary["min_clearance_m"] > 0.375


def wall_costmap():
    data = np.zeros((60, 60), np.int8)
    data[:, 30] = 100
    return costmap_from_grid(OccupancyGrid(data, 0.1), CostmapConfig(resolution_m=0.1, inflation_radius_m=0.5))


def test_each_failure_mode_raises_its_own_error():
    cm = wall_costmap()
    with pytest.raises(StartOutsideMap, match=r"start \(-1.00, 1.00\) lies outside the map \(x 0.00..6.00 m, y 0.00..6.00 m\)"):
        plan_path(cm, (-1, 1), (1, 1))
    with pytest.raises(GoalOutsideMap, match=r"goal \(1.00, 7.00\) lies outside the map"):
        plan_path(cm, (1, 1), (1, 7))
    with pytest.raises(StartOccupied, match=r"start \(3.05, 1.00\) lies in lethal obstacle \(cost 254\)"):
        plan_path(cm, (3.05, 1.0), (1, 1))
    with pytest.raises(GoalOccupied, match=r"goal \(2.85, 1.00\) lies in inscribed inflation \(cost 253\)"):
        plan_path(cm, (1, 1), (2.85, 1.0))
    with pytest.raises(GoalOccupied, match=r"goal \(2.55, 1.00\) lies in the clearance margin of an obstacle \(cost 173\)"):
        plan_path(cm, (1, 1), (2.55, 1.0))
    with pytest.raises(NoPathFound, match=r"no path from start \(1.00, 1.00\) to goal \(5.00, 1.00\)"):
        plan_path(cm, (1, 1), (5, 1))
    with pytest.raises(UnknownPlanner, match="unknown planner 'rrt'"):
        GlobalPlanner(name="rrt")


def test_an_occupied_goal_snaps_to_the_nearest_free_cell_within_the_tolerance():
    cm = wall_costmap()
    plan = plan_path(cm, (1, 1), (2.85, 1.0), PlannerConfig(snap_tolerance_m=0.5, clearance_margin_m=0.0))
    assert plan.goal_cell == (10, 26)  # 0.4 m left of the wall's cells: the first below inscribed
    plan = plan_path(cm, (1, 1), (2.85, 1.0), PlannerConfig(snap_tolerance_m=0.5))
    assert plan.goal_cell == (10, 24)  # 0.6 m: the first beyond inscribed radius + the 0.15 m margin
    with pytest.raises(GoalOccupied, match="no free cell is within 0.10 m"):
        plan_path(cm, (1, 1), (2.85, 1.0), PlannerConfig(snap_tolerance_m=0.1))
