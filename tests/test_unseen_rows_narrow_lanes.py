"""orchard-plan --rows on rows closer than the robot fits between: 5 rows 1.5 m apart of 0.8 m
trees 1 m apart (0.7 m between the canopies against the 0.75 m wide footprint), mapped up to
x = 20 m. Before: 'lane 0 ...: its exit: goal (21.52, 2.26) lies in unknown space (cost 255)', a
goal the user never gave and not the cause; now the lanes are left out as ones the robot does not
fit into, and a robot small enough drives them."""

import json
import subprocess
import sys
from pathlib import Path

from datasets.map_io import save_map
from datasets.records import OccupancyGrid
from navigation.experiments import framed
from navigation.synthetic_maps import orchard_grid

BIN = Path(sys.executable).parent


def narrow_rows_map(path: Path) -> Path:
    grid = framed(orchard_grid(30, 9, row_spacing_m=1.5, tree_spacing_m=1.0, trunk_radius_m=0.4, headland_m=3.0))
    data = grid.data.copy()
    data[:, int((20.0 - grid.origin_xy[0]) / grid.resolution_m):] = OccupancyGrid.UNKNOWN
    save_map(OccupancyGrid(data, grid.resolution_m, grid.origin_xy, grid.frame), path)
    return path


def plan(tmp_path: Path, *extra: str) -> subprocess.CompletedProcess:
    map_yaml = narrow_rows_map(tmp_path / "narrow.yaml")
    return subprocess.run([str(BIN / "orchard-plan"), "--map", str(map_yaml), "--rows", "--start", "1,0.75",
                           "-o", str(tmp_path / "plan"), "--json", *extra], capture_output=True, text=True, timeout=300)


def test_rows_the_robot_does_not_fit_between_are_named_as_such(tmp_path):
    res = plan(tmp_path)
    assert res.returncode == 1
    assert res.stderr.strip() == (f"orchard-plan: error: no lane of the 4 between the 5 tree rows found in "
                                  f"{tmp_path / 'narrow.yaml'} can be driven: the robot does not fit between its rows")
    assert not (tmp_path / "plan").exists()


def test_a_robot_that_fits_drives_the_same_lanes_up_to_the_mapped_end(tmp_path):
    config = tmp_path / "small.yaml"
    config.write_text("footprint:\n  length_m: 0.3\n  width_m: 0.2\ncostmap:\n  inflation_radius_m: 0.2\n"
                      "planner:\n  clearance_margin_m: 0.05\n")
    res = plan(tmp_path, "--config", str(config))
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["lanes"] == 5 and "lanes_left_out" not in summary  # the 4 inner lanes and an outer one
    assert min(summary["coverage_per_lane"]) >= 0.99 and "warnings" not in summary
