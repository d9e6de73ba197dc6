import numpy as np
import pytest

from datasets.records import OccupancyGrid
from navigation.config import CostmapConfig, FootprintConfig
from navigation.costmap import INSCRIBED, LETHAL, UNKNOWN, inflation_cost
from navigation.costmaps import LayeredCostmap, costmap_from_grid
from navigation.guide_nodes import centre_cost, pose_cost, slide_across


def single_obstacle(n=80, res=0.05):
    data = np.zeros((n, n), np.int8)
    data[n // 2, n // 2] = 100
    return OccupancyGrid(data, res)


def test_inflation_follows_the_costmap_2d_law_cell_by_cell():
    cm = costmap_from_grid(single_obstacle(), CostmapConfig(inflation_radius_m=0.6))
    rows, cols = np.indices(cm.shape)
    d = np.hypot(rows - 40, cols - 40) * 0.05
    expected = np.where(d <= 0.6 + 1e-9, np.floor(252 * np.exp(-3.0 * (d - 0.375))), 0)
    expected = np.where(d <= 0.375 + 1e-9, INSCRIBED, expected)
    expected[40, 40] = LETHAL
    np.testing.assert_array_equal(cm.cost, expected.astype(np.uint8))
    assert cm.cost[40, 48] == 233  # d = 0.40 m: floor(252 exp(-0.075))
    assert cm.cost[40, 52] == 128  # d = 0.60 m, the inflation radius itself
    assert cm.cost[40, 53] == 0


def test_an_inflation_radius_below_the_inscribed_radius_leaves_the_rest_uninflated():
    cost = inflation_cost(np.array([0.0, 0.25, 0.30, 0.35]), 0.05, 0.375, 0.3, 3.0)
    np.testing.assert_array_equal(cost, [LETHAL, INSCRIBED, INSCRIBED, 0])


def test_unknown_cells_stay_unknown_unless_inflation_makes_them_inscribed():
    data = np.full((40, 40), -1, np.int8)
    data[:, :20] = 0
    data[20, 19] = 100
    cm = costmap_from_grid(OccupancyGrid(data, 0.05))
    assert cm.cost[20, 21] == INSCRIBED  # unknown, 0.10 m from the obstacle
    assert cm.cost[20, 35] == UNKNOWN
    assert cm.cost[20, 5] == 0


def test_the_default_footprint_has_an_inscribed_radius_of_0_375_m():
    assert FootprintConfig().inscribed_radius_m == pytest.approx(0.375)


def test_the_obstacle_layer_marks_returns_in_the_height_band_and_clears_along_the_beam():
    grid = OccupancyGrid(np.zeros((100, 100), np.int8), 0.05)
    layered = LayeredCostmap(grid, CostmapConfig(), FootprintConfig())
    sensor = np.array([1.0, 2.5, 0.9])
    layered.obstacles.update(np.array([[3.0, 2.5, 0.5], [2.0, 1.0, 0.1], [4.0, 4.0, 0.5]]), sensor)
    marks = layered.obstacles.marks
    assert marks[50, 60]          # 2.0 m away, in the band
    assert not marks[20, 40]      # 0.1 m high: ground clutter
    assert not marks[80, 80]      # beyond obstacle_range (3.6 m)
    # the obstacle moves 1 m further away: the old mark is cleared by the new beam
    layered.obstacles.update(np.array([[4.0, 2.5, 0.5]]), sensor)
    assert not marks[50, 60] and marks.sum() == 0  # 3.0 m: cleared to it but not marked (range 2.5 m)


def test_the_local_costmap_is_a_10_m_window_on_the_global_cells():
    grid = single_obstacle(400)
    layered = LayeredCostmap(grid, CostmapConfig(), FootprintConfig())
    local = layered.local_costmap((10.0, 10.0))
    assert local.shape == (200, 200)
    assert local.cost_at(np.array([10.025, 10.025])) == LETHAL
    np.testing.assert_array_equal(local.cost[100, 100:110], layered.global_costmap().cost[200, 200:210])
    corner = layered.local_costmap((0.5, 0.5))
    assert corner.cost_at(np.array([-1.0, -1.0])) == UNKNOWN


def test_the_cost_of_a_footprint_clearance_is_the_inflation_law_beyond_the_inscribed_radius():
    cm = costmap_from_grid(single_obstacle(), CostmapConfig(inflation_radius_m=0.6))
    np.testing.assert_array_equal(cm.cost_of_clearance(np.array([0.025, 0.225, 0.30])), [233, 128, 0])
    assert cm.cost_of_clearance(np.array([0.0]))[0] == INSCRIBED


def gap_costmap(inflation_radius_m):
    """Two walls 1.5 m apart (y = 1.0 and y = 2.5), lethal rows of cells."""
    data = np.zeros((70, 80), np.int8)
    data[19, :] = data[50, :] = 100  # cell centres at y = 0.975 and 2.525
    return costmap_from_grid(OccupancyGrid(data, 0.05), CostmapConfig(inflation_radius_m=inflation_radius_m))


def test_a_guide_node_slides_to_the_middle_of_a_gap_when_both_sides_are_inflated():
    cm = gap_costmap(1.0)
    slid = slide_across(np.array([[2.0, 1.5]]), np.array([[1.0, 0.0]]), cm, 1.0, 0.25)
    assert slid[0, 1] == pytest.approx(1.75, abs=0.051)


def test_a_guide_node_slides_only_to_the_edge_of_the_inflation_when_the_gap_has_free_cells():
    cm = gap_costmap(0.6)
    slid = slide_across(np.array([[2.0, 1.4]]), np.array([[1.0, 0.0]]), cm, 1.0, 0.25)
    assert slid[0, 1] == pytest.approx(0.975 + 0.6, abs=0.051)  # the nearest cell the inflation leaves free
    assert centre_cost(cm, slid, 0.25)[0] == 0.0


def test_the_pose_cost_is_the_inflated_cost_or_the_near_collision_cost_whichever_is_higher():
    cost = pose_cost(np.array([0, 0, 126, 254], np.uint8), np.array([0.5, 0.05, 0.5, 0.5]), 0.25)
    np.testing.assert_allclose(cost, [0.0, 0.8, 126 / 253, 1.0], rtol=1e-6)
