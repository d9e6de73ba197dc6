"""orchard-plan --rows where a lane is walled off at one end: a fence across it 0.35 m beyond the
last trunks (3 rows of 21 trees 1 m apart, 4 m between rows; the trees stand too close for the
robot to pass between them). The lane's far end, 1.5 m beyond the row ends, lies past the fence
in the headland, reachable round the block: the leg to it went round, and the lane was driven
from there back along the far side of the fence. Before: that lane 3 % covered (a warning), the
route 112.5 m; now the lane is entered at its open end, driven up to the fence and left the way
it came, every lane 100 % covered (up to the fence). On the same block with trees 2 m apart
orchard-navigate --sim drives the route: 8 of 8 waypoints, closest approach 0.244 m (with the
lane's end 0.5 m from the fence the controller was stuck 0.17 m short of it)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from datasets.map_io import save_map
from datasets.records import OccupancyGrid
from navigation.experiments import framed
from navigation.synthetic_maps import orchard_grid

BIN = Path(sys.executable).parent


def fenced_lane_map(path):
    """Rows at y 4, 8 and 12 m, trees x 5..25 m (0.25 m trunks); a fence x 25.6-25.8 m, y 3.4-8.6 m."""
    grid = framed(orchard_grid(30, 17, tree_spacing_m=1.0))
    data = grid.data.copy()
    res, (x0, y0) = grid.resolution_m, grid.origin_xy
    r0, r1 = int((3.4 - y0) / res), int((8.6 - y0) / res)
    c0, c1 = int((25.6 - x0) / res), int((25.8 - x0) / res)
    data[r0:r1 + 1, c0:c1 + 1] = OccupancyGrid.OCCUPIED
    save_map(OccupancyGrid(data, res, grid.origin_xy, grid.frame), path)
    return path


def test_a_lane_walled_off_at_one_end_is_driven_in_from_its_open_end_and_out_again(tmp_path):
    map_yaml = fenced_lane_map(tmp_path / "fenced.yaml")
    res = subprocess.run([str(BIN / "orchard-plan"), "--map", str(map_yaml), "--start", "1,2", "--rows",
                          "-o", str(tmp_path / "plan"), "--json"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""
    summary = json.loads(res.stdout)
    assert summary["lanes"] == 4 and summary["coverage_per_lane"] == [1.0] * 4
    mission = yaml.safe_load((tmp_path / "plan" / "waypoints.yaml").read_text())
    points = [(w["x"], w["y"]) for w in mission["waypoints"]]
    entry, exit_ = np.array(points[2]), np.array(points[3])  # lane 1, between the rows at 4 and 8 m
    np.testing.assert_allclose(entry, [3.5, 6.0], atol=0.05)  # its open end, 1.5 m before the rows
    # in front of the fence, half the footprint's length more than a plan's end needs (0.5 m from
    # the fence the controller found no admissible motion 0.17 m short of it)
    assert abs(exit_[1] - 6.0) < 0.05 and exit_[0] == pytest.approx(24.56, abs=0.06)
