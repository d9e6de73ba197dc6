"""`orchard-plan --rows`: the coverage route of every lane, on synthetic orchard grids and on the
simulator's ground-truth orchard maps (3 rows of 15 m, seed 0; 4 rows of 30 m, seed 1, cached).

Coverage is measured against the lanes of the ground truth (centre lines between the true rows
and half a spacing beyond the outer ones, over the rows' length), not against the lanes the
module derives."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial import cKDTree

from datasets.map_io import load_map, save_map
from datasets.records import OccupancyGrid
from navigation.config import NavigationConfig
from navigation.costmap import INSCRIBED
from navigation.costmaps import costmap_from_grid
from navigation.errors import NoTreeRows
from navigation.experiments import framed
from navigation.mission import load_mission
from navigation.planners.postprocess import densify
from navigation.row_coverage import plan_row_coverage
from navigation.synthetic_maps import maze_grid, orchard_grid

BIN = Path(sys.executable).parent
CFG = NavigationConfig()


def true_lane_coverage(path_xy, rows_y_m, x_range_m, radius_m=0.3):
    """(L,) share of each true lane centre line (every 5 cm over the rows' x range) within
    `radius_m` of the route; lanes bottom to top."""
    rows_y = np.sort(np.asarray(rows_y_m, float))
    gap = float(np.diff(rows_y).mean())
    lanes_y = np.concatenate([[rows_y[0] - gap / 2], (rows_y[:-1] + rows_y[1:]) / 2, [rows_y[-1] + gap / 2]])
    xs = np.arange(x_range_m[0], x_range_m[1] + 1e-9, 0.05)
    tree = cKDTree(densify(path_xy, 0.02))
    return np.array([(tree.query(np.column_stack([xs, np.full_like(xs, y)]))[0] <= radius_m).mean() for y in lanes_y])


def route_cost(costmap, path_xy):
    return costmap.cost_at(densify(path_xy, costmap.resolution_m / 2))


def lane_ys(route):
    return np.array([(lane.entry_xy[1] + lane.exit_xy[1]) / 2 for lane in route.lanes])


@pytest.fixture(scope="module")
def synthetic():
    grid = framed(orchard_grid(30, 20))  # rows at y = 4, 8, 12, 16; trees x = 5..25
    return grid, costmap_from_grid(grid, CFG.costmap, CFG.footprint)


def test_every_lane_of_a_synthetic_orchard_is_covered_in_serpentine_order_clear_of_the_trees(synthetic):
    grid, costmap = synthetic
    route, model = plan_row_coverage(grid, costmap, (2.0, 1.5), CFG)
    assert len(model.rows) == 4 and len(route.lanes) == 5  # 3 inner lanes and both outer ones
    np.testing.assert_allclose(lane_ys(route), [2, 6, 10, 14, 18], atol=0.15)
    coverage = true_lane_coverage(route.path_xy, [4, 8, 12, 16], (5.0, 25.0))
    assert coverage.min() >= 0.9
    np.testing.assert_allclose(coverage, 1.0, atol=0.01)  # measured 1.000 on every lane
    np.testing.assert_allclose(route.coverage, coverage, atol=0.02)  # the summary's figure agrees
    assert (route_cost(costmap, route.path_xy) < INSCRIBED).all()
    # serpentine: bottom lane first (nearest the start), neighbour after neighbour, alternating
    assert [lane.index for lane in route.lanes] == [0, 1, 2, 3, 4]
    directions = np.sign([lane.exit_xy[0] - lane.entry_xy[0] for lane in route.lanes])
    np.testing.assert_array_equal(directions, [1, -1, 1, -1, 1])
    # entered and left beyond the row ends (1.5 m margin), along the lane
    assert min(lane.entry_xy[0] for lane in route.lanes[::2]) < 5.0 - 1.0
    assert max(lane.exit_xy[0] for lane in route.lanes[::2]) > 25.0 + 1.0
    # the route runs from the start to the last lane's exit: 5 lanes of ~23 m plus 4 turns of ~4 m
    np.testing.assert_allclose(route.path_xy[0], [2.0, 1.5], atol=0.05)
    assert 5 * 22.0 + 4 * 4.0 <= route.length_m <= 5 * 23.5 + 4 * 8.0 + 3.0  # measured 132.9 m


@pytest.mark.parametrize("map_end_x_m", [26.5, 25.6])
def test_a_block_mapped_only_up_to_its_row_ends_is_still_covered(synthetic, map_end_x_m):
    # The map stops within the 1.5 m lane margin beyond the trees (x = 25): before, the lane exits
    # were pulled back only to cells below inscribed cost, next to the unknown space the planner
    # keeps its clearance from, and planning failed ("goal (26.49, 2.01) lies in the clearance
    # margin of an obstacle (cost 0)").
    grid, _ = synthetic
    data = grid.data.copy()
    xs = grid.origin_xy[0] + (np.arange(data.shape[1]) + 0.5) * grid.resolution_m
    data[:, xs > map_end_x_m] = -1
    partial = OccupancyGrid(data, grid.resolution_m, grid.origin_xy, grid.frame)
    costmap = costmap_from_grid(partial, CFG.costmap, CFG.footprint)
    route, _ = plan_row_coverage(partial, costmap, (2.0, 1.5), CFG)
    assert len(route.lanes) == 5
    assert (route_cost(costmap, route.path_xy) < INSCRIBED).all()
    coverage = true_lane_coverage(route.path_xy, [4, 8, 12, 16], (5.0, min(25.0, map_end_x_m - 1.0)))
    np.testing.assert_allclose(coverage, 1.0, atol=0.01)


def test_a_start_by_the_top_lane_sweeps_downwards_and_an_inner_start_jumps_once(synthetic):
    grid, costmap = synthetic
    top, _ = plan_row_coverage(grid, costmap, (27.0, 18.5), CFG)
    assert [lane.index for lane in top.lanes] == [4, 3, 2, 1, 0]
    assert top.lanes[0].exit_xy[0] < top.lanes[0].entry_xy[0]  # entered from the end nearer the start
    inner, _ = plan_row_coverage(grid, costmap, (15.0, 14.0), CFG)
    order = [lane.index for lane in inner.lanes]
    assert order[0] == 3 and sorted(order) == [0, 1, 2, 3, 4]
    assert int((np.abs(np.diff(order)) != 1).sum()) == 1  # towards the nearer edge, then across once
    assert order == [3, 4, 2, 1, 0]


@pytest.fixture(scope="module", params=[(0, {"rows": 3, "row_length_m": 15.0}), (1, {"rows": 4, "row_length_m": 30.0})],
                ids=["3 rows", "4 rows"])
def sim_orchard(request):
    from datasets.sim import cached_run

    seed, world = request.param
    run = cached_run("orchard-rows", None, seed, world=world)
    return run / "ground_truth_map.yaml", yaml.safe_load((run / "world.yaml").read_text())["world"]


def test_the_cli_covers_every_lane_of_a_simulated_orchard_and_writes_a_mission(sim_orchard, tmp_path):
    map_yaml, world = sim_orchard
    rows_y, x_range = world["rows_y_m"], world["row_x_range_m"]
    start = (x_range[0] - 2.0, min(rows_y) - 2.5)
    out = tmp_path / "plan"
    res = subprocess.run([str(BIN / "orchard-plan"), "--map", str(map_yaml), "--rows", "--start",
                          f"{start[0]},{start[1]},0", "-o", str(out), "--json"], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    n_lanes = len(rows_y) + 1
    assert summary["rows"] == len(rows_y) and summary["lanes"] == n_lanes
    assert summary["lane_order"] == list(range(n_lanes))
    assert json.loads((out / "plan.json").read_text()) == summary
    path = np.loadtxt(out / "path.csv", delimiter=",", skiprows=1)
    coverage = true_lane_coverage(path[:, :2], rows_y, x_range)
    assert coverage.min() >= 0.9
    np.testing.assert_allclose(coverage, 1.0, atol=0.01)  # measured 1.000 on every lane of both worlds
    assert summary["coverage_min"] >= 0.9 and summary["route_length_m"] == pytest.approx(
        np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1).sum(), rel=1e-3)
    grid = load_map(map_yaml)
    costmap = costmap_from_grid(grid, CFG.costmap, CFG.footprint)
    assert (route_cost(costmap, path[:, :2]) < INSCRIBED).all()
    assert (out / "plan.png").stat().st_size > 1000
    mission = load_mission(out / "waypoints.yaml")
    assert len(mission.waypoints) == 2 * n_lanes
    assert (mission.start.x, mission.start.y, mission.start.yaw) == pytest.approx((*start, 0.0))
    ys = np.array([w.y for w in mission.waypoints]).reshape(n_lanes, 2).mean(axis=1)
    rows_y = np.sort(rows_y)
    expected = np.concatenate([[rows_y[0] - 2.0], (rows_y[:-1] + rows_y[1:]) / 2, [rows_y[-1] + 2.0]])
    np.testing.assert_allclose(ys, expected, atol=0.2)


def test_a_map_without_rows_is_refused_in_one_line(tmp_path):
    grid = maze_grid(8, seed=0)
    with pytest.raises(NoTreeRows, match=r"^no tree rows found in maze: --rows needs an orchard map$"):
        plan_row_coverage(grid, costmap_from_grid(grid, CFG.costmap, CFG.footprint), (1.5, 1.5), CFG, map_name="maze")
    map_yaml = tmp_path / "maze.yaml"
    save_map(grid, map_yaml)
    res = subprocess.run([str(BIN / "orchard-plan"), "--map", str(map_yaml), "--rows", "--start", "1.5,1.5",
                          "-o", str(tmp_path / "out")], capture_output=True, text=True, timeout=60)
    assert res.returncode == 1
    assert f"no tree rows found in {map_yaml}: --rows needs an orchard map" in res.stderr + res.stdout
    assert "Traceback" not in res.stderr
    both = subprocess.run([str(BIN / "orchard-plan"), "--map", str(map_yaml), "--rows", "--goal", "3,3", "--start",
                           "1.5,1.5", "-o", str(tmp_path / "out2")], capture_output=True, text=True, timeout=60)
    assert both.returncode == 1
    assert "--rows plans a route through every lane: it takes no --goal" in both.stderr + both.stdout
