"""orchard-plan's path.csv begins at the asked start and ends at the asked goal. Before, both ends
were their cells' centres: a goal at (17.96, 18.04) on a 0.05 m map ended at (17.975, 18.025),
up to 3.5 cm from where it was asked. The closed loop's replans keep the cells' centres (its
clearance past obstacles was measured on them: exact ends cost test_nav_obstacles 2-3 cm)."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from datasets.map_io import save_map
from navigation.costmaps import costmap_from_grid
from navigation.experiments import framed
from navigation.planners import GlobalPlanner
from navigation.synthetic_maps import orchard_grid

BIN = Path(sys.executable).parent


@pytest.fixture(scope="module")
def orchard():
    return framed(orchard_grid(20, 20))


def test_path_csv_runs_from_the_asked_start_to_the_asked_goal(orchard, tmp_path):
    save_map(orchard, tmp_path / "orchard.yaml")
    out = tmp_path / "plan"
    res = subprocess.run([str(BIN / "orchard-plan"), "--map", str(tmp_path / "orchard.yaml"), "--start", "2.012,1.989",
                          "--goal", "17.96,18.04,1.2", "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    rows = np.loadtxt(out / "path.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[0, :2], [2.012, 1.989], atol=1e-6)
    np.testing.assert_allclose(rows[-1], [17.96, 18.04, 1.2], atol=1e-6)


@pytest.mark.parametrize("planner", ["astar", "dijkstra", "improved-astar"])
def test_each_planner_keeps_the_search_and_moves_only_the_ends(orchard, planner):
    costmap = costmap_from_grid(orchard)
    plan = GlobalPlanner(name=planner).plan(costmap, (2.012, 1.989), (17.96, 18.04), exact_ends=True)
    np.testing.assert_allclose(plan.path_xy[[0, -1]], [[2.012, 1.989], [17.96, 18.04]], atol=1e-12)
    # the cells searched are the cells of the points asked
    assert plan.start_cell == tuple(costmap.world_to_grid(np.array([2.012, 1.989])))
    assert plan.goal_cell == tuple(costmap.world_to_grid(np.array([17.96, 18.04])))
    assert plan.min_clearance_m > 0.3


def test_start_and_goal_in_one_cell_give_the_two_points(orchard):
    plan = GlobalPlanner().plan(costmap_from_grid(orchard), (2.01, 2.01), (2.04, 2.03), exact_ends=True)
    np.testing.assert_allclose(plan.path_xy, [[2.01, 2.01], [2.04, 2.03]], atol=1e-12)


def test_without_exact_ends_the_plan_still_runs_between_the_cells_centres(orchard):
    costmap = costmap_from_grid(orchard)
    plan = GlobalPlanner().plan(costmap, (2.012, 1.989), (17.96, 18.04))
    np.testing.assert_allclose(plan.path_xy[[0, -1]], costmap.grid_to_world(np.array([plan.start_cell, plan.goal_cell])))
