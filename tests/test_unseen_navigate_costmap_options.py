"""orchard-navigate --sim with costmap options a user may try. A local costmap narrower than the
robot (local_size_m 1.0 for the 1.0 x 0.75 m footprint, 1.25 m across its corners) read unknown
under the footprint's corners, so DWA found no admissible motion: the mission ended 'stuck' after
10 s, exit 3. Now the setting is refused with the config, before anything drives; 1.3 m drives."""

import subprocess
import sys
from pathlib import Path

import pytest

from datasets.map_io import save_map
from navigation.config import CostmapConfig, FootprintConfig, NavigationConfig
from navigation.experiments import framed
from navigation.synthetic_maps import orchard_grid

BIN = Path(sys.executable).parent


def test_a_local_costmap_narrower_than_the_robot_is_refused_before_driving(tmp_path):
    save_map(framed(orchard_grid(20, 20)), tmp_path / "orchard.yaml")
    (tmp_path / "wp.yaml").write_text("start: {x: 2.0, y: 2.0, yaw: 0.0}\nwaypoints:\n  - {x: 10.0, y: 2.0, yaw: 0.0}\n")
    (tmp_path / "local.yaml").write_text("costmap:\n  local_size_m: 1.0\n")
    res = subprocess.run([str(BIN / "orchard-navigate"), "--map", str(tmp_path / "orchard.yaml"), "--waypoints",
                          str(tmp_path / "wp.yaml"), "--sim", "--config", str(tmp_path / "local.yaml"),
                          "-o", str(tmp_path / "nav")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 1
    assert res.stderr.strip() == ("orchard-navigate: error: NavigationConfig: costmap local_size_m 1 is smaller than "
                                  "the footprint's diagonal (1.25 m): the local costmap must hold the robot")
    assert not (tmp_path / "nav").exists()


def test_the_bound_follows_the_footprint():
    NavigationConfig(costmap=CostmapConfig(local_size_m=1.3))  # drove to its waypoint (completed, exit 0)
    with pytest.raises(ValueError, match=r"local_size_m 3 is smaller than the footprint's diagonal \(3\.61 m\)"):
        NavigationConfig(footprint=FootprintConfig(3.0, 2.0), costmap=CostmapConfig(local_size_m=3.0))
