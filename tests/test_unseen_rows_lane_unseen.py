"""orchard-plan --rows on a block explored only partway along its rows (trees x 5-25 m, free space
known up to x = 12 m, unknown beyond but for a pocket of free cells seen far down lane 1). Before, the lane exits were pulled back only onto passable
cells, one on a pocket the start could not reach, and the plan was refused ("lane 1 ...: its
entry: no path from start ... not connected through traversable cells"); now each end is pulled
back onto a cell reachable from the start and the coverage is measured up to the row ends."""

import numpy as np
import pytest

from datasets.records import OccupancyGrid
from navigation.config import NavigationConfig
from navigation.costmap import INSCRIBED
from navigation.costmaps import costmap_from_grid
from navigation.experiments import framed
from navigation.planners.postprocess import densify
from navigation.row_coverage import plan_row_coverage
from navigation.synthetic_maps import orchard_grid

CFG = NavigationConfig()


@pytest.fixture(scope="module")
def explored_partway():
    grid = framed(orchard_grid(30, 20))  # rows at y = 4, 8, 12, 16; trees x = 5..25
    data = grid.data.copy()
    xs = grid.origin_xy[0] + (np.arange(data.shape[1]) + 0.5) * grid.resolution_m
    unseen = xs > 12.0
    data[:, unseen] = np.where(data[:, unseen] == 100, 100, -1)  # the trees seen from afar, the ground not
    ys = grid.origin_xy[1] + (np.arange(data.shape[0]) + 0.5) * grid.resolution_m
    pocket = (np.abs(ys - 10.0) < 1.2)[:, None] & ((xs > 19.0) & (xs < 24.0))[None, :]
    data[pocket] = 0  # ground seen between the trees far down lane 1, walled off by unknown cells
    partial = OccupancyGrid(data, grid.resolution_m, grid.origin_xy, grid.frame)
    return partial, costmap_from_grid(partial, CFG.costmap, CFG.footprint)


def test_lanes_into_unseen_space_end_where_the_start_reaches_and_say_how_much_is_covered(explored_partway):
    grid, costmap = explored_partway
    route, model = plan_row_coverage(grid, costmap, (2.0, 1.5), CFG)
    # the outer lanes run through unknown space (left out as before); the 3 inner ones are kept
    assert [lane.index for lane in route.lanes] == [0, 1, 2]
    ends = np.array([[lane.entry_xy, lane.exit_xy] for lane in route.lanes])  # (3, 2, 2)
    np.testing.assert_allclose(ends[:, :, 1], [[6, 6], [10, 10], [14, 14]], atol=0.05)  # along the lanes
    # entered 1.5 m before the trees (x 3.5), left where the known free space ends less the clearance
    np.testing.assert_allclose(ends[:, :, 0], [[3.44, 11.48], [11.47, 3.44], [3.52, 11.47]], atol=0.05)
    assert (costmap.cost_at(densify(route.path_xy, costmap.resolution_m / 2)) < INSCRIBED).all()
    np.testing.assert_allclose(route.length_m, 38.32, atol=0.3)  # 3 lanes of 8 m, 2 turns, the way in
    # coverage up to the row ends (x 25): about (11.47 - 3.44 + 0.3) / (25 - 3.44) = 0.387 of each lane
    np.testing.assert_allclose(route.coverage, [0.383, 0.385, 0.384], atol=0.005)
    summary = route.summary()
    assert summary["coverage_per_lane"] == [0.383, 0.3853, 0.3843] and summary["coverage_min"] == 0.383


def test_the_command_warns_how_far_short_of_the_row_ends_the_route_stops(explored_partway, tmp_path):
    import warnings

    from navigation.plan_job import run_row_plan

    grid, _ = explored_partway
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        summary = run_row_plan(grid, (2.0, 1.5), None, CFG, tmp_path, "the map")
    line = ("the route stops short of the row ends (lane 0 13.7 m, lane 1 13.7 m, lane 2 13.6 m): the map beyond "
            "is unknown or not reachable from the start")
    assert [str(w.message) for w in caught] == [line]
    assert summary["warnings"] == [line]
    assert (tmp_path / "path.csv").exists() and (tmp_path / "waypoints.yaml").exists()


def test_a_lane_wholly_in_unseen_space_is_left_out_with_its_reason_not_the_plan_refused(explored_partway, tmp_path):
    import warnings

    from navigation.plan_job import run_row_plan

    grid, _ = explored_partway
    data = grid.data.copy()
    ys = grid.origin_xy[1] + (np.arange(data.shape[0]) + 0.5) * grid.resolution_m
    data[ys > 12.3] = np.where(data[ys > 12.3] == 100, 100, -1)  # nothing seen of the ground beyond the third row
    unseen_top = OccupancyGrid(data, grid.resolution_m, grid.origin_xy, grid.frame)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        summary = run_row_plan(unseen_top, (2.0, 1.5), None, CFG, tmp_path, "the map")
    reason = "lane 2 from (5.02, 13.99) to (25.06, 14.03): no free cell of the map on it (unseen space)"
    cut = ("the route stops short of the row ends (lane 0 13.7 m, lane 1 13.7 m): the map beyond is unknown or not "
           "reachable from the start")
    assert [str(w.message) for w in caught] == [f"left out {reason}", cut]
    assert summary["warnings"] == [f"left out {reason}", cut] and summary["lanes_left_out"] == [reason]
    assert summary["lanes"] == 2 and summary["lane_order"] == [0, 1]
    assert summary["coverage_per_lane"] == [0.383, 0.3853]
    np.testing.assert_allclose(summary["route_length_m"], 26.37, atol=0.3)  # 2 lanes of 8 m, 1 turn, the way in


def test_rows_wholly_in_unseen_space_are_refused_in_one_line(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    from datasets.map_io import save_map

    grid = framed(orchard_grid(30, 20))
    data = grid.data.copy()
    ys = grid.origin_xy[1] + (np.arange(data.shape[0]) + 0.5) * grid.resolution_m
    data[ys > 1.8] = np.where(data[ys > 1.8] == 100, 100, -1)  # only the strip by the start seen
    save_map(OccupancyGrid(data, grid.resolution_m, grid.origin_xy, grid.frame), tmp_path / "unseen.yaml")
    res = subprocess.run([str(Path(sys.executable).parent / "orchard-plan"), "--map", str(tmp_path / "unseen.yaml"),
                          "--start", "2,0.9", "--rows", "-o", str(tmp_path / "plan")], capture_output=True, text=True,
                         timeout=300)
    assert res.returncode == 1
    assert res.stderr.strip() == (f"orchard-plan: error: no lane of the 3 between the 4 tree rows found in "
                                  f"{tmp_path / 'unseen.yaml'} has a free cell of the map on it: the rows lie in unseen space")
    assert not (tmp_path / "plan").exists()
