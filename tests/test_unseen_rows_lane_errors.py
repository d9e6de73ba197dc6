"""orchard-plan --rows where a lane cannot be reached (walled in). Before, the planner's line named
a goal the user never gave, 'no path from start (26.53, 2.12) to goal (26.65, 6.10): ...', with no
word that it was a lane's end; now the line says which lane, where it runs and which of its ends."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from datasets.map_io import save_map
from datasets.records import OccupancyGrid
from navigation.experiments import framed
from navigation.synthetic_maps import orchard_grid

BIN = Path(sys.executable).parent


def walled_in_lane_map(path: Path) -> Path:
    """Two rows (y 4 and 8 m, trees x 5-25 m) and a wall round the inner lane between them."""
    grid = framed(orchard_grid(30, 13))
    data = grid.data.copy()
    res, (x0, y0) = grid.resolution_m, grid.origin_xy
    rows = ((np.array([3.4, 3.5, 8.5, 8.6]) - y0) / res).astype(int)
    cols = ((np.array([2.0, 2.1, 27.9, 28.0]) - x0) / res).astype(int)
    data[rows[0]:rows[1] + 1, cols[0]:cols[3] + 1] = 100
    data[rows[2]:rows[3] + 1, cols[0]:cols[3] + 1] = 100
    data[rows[0]:rows[3] + 1, cols[0]:cols[1] + 1] = 100
    data[rows[0]:rows[3] + 1, cols[2]:cols[3] + 1] = 100
    save_map(OccupancyGrid(data, res, grid.origin_xy, grid.frame), path)
    return path


def test_a_lane_no_leg_reaches_is_named_with_its_end(tmp_path):
    map_yaml = walled_in_lane_map(tmp_path / "walled.yaml")
    res = subprocess.run([str(BIN / "orchard-plan"), "--map", str(map_yaml), "--start", "1,2", "--rows",
                          "-o", str(tmp_path / "plan")], capture_output=True, text=True, timeout=300)
    assert res.returncode == 1
    line = res.stderr.strip()
    assert len(line.splitlines()) == 1
    assert line.startswith("orchard-plan: error: lane 1 of the 3 between the 2 tree rows found, from ("), line
    assert "): its entry: no path from start (" in line and "not connected through traversable cells" in line, line
    assert not (tmp_path / "plan").exists()


def test_lanes_the_robot_does_not_fit_are_named_in_a_warning(tmp_path):
    """A 3.4 m wide footprint between rows 4 m apart: before, exit 0 with coverage 0.03 in the summary only."""
    map_yaml = tmp_path / "rows.yaml"
    save_map(framed(orchard_grid(30, 13)), map_yaml)
    config = tmp_path / "wide.yaml"
    config.write_text("footprint:\n  length_m: 3.5\n  width_m: 3.4\n")
    res = subprocess.run([str(BIN / "orchard-plan"), "--map", str(map_yaml), "--start", "2,6", "--rows", "--config",
                          str(config), "-o", str(tmp_path / "plan"), "--json"], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    low = [share for share in summary["coverage_per_lane"] if share < 0.95]
    assert low and max(low) < 0.1
    line = ("the route leaves lanes uncovered (lane 0 3 %, lane 1 3 % of the centre line within 0.3 m): the robot "
            "does not fit between those rows, or something blocks them")
    inflation = ("costmap inflation_radius_m 0.6 m is below the footprint's inscribed radius 1.7 m: the inflated cost "
                 "does not cover the footprint (plans keep 1.85 m from obstacles by planner clearance_margin_m)")
    assert res.stderr.strip().splitlines() == [f"orchard-plan: warning: {inflation}", f"orchard-plan: warning: {line}"]
    assert summary["warnings"] == [line]


def test_a_start_in_an_obstacle_keeps_the_planners_line(tmp_path):
    map_yaml = tmp_path / "rows.yaml"
    save_map(framed(orchard_grid(30, 13)), map_yaml)
    res = subprocess.run([str(BIN / "orchard-plan"), "--map", str(map_yaml), "--start", "-0.02,6", "--rows",
                          "-o", str(tmp_path / "plan")], capture_output=True, text=True, timeout=300)
    assert res.returncode == 1
    assert res.stderr.strip() == "orchard-plan: error: start (-0.02, 6.00) lies in inscribed inflation (cost 253)"
