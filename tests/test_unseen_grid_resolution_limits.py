"""Grid resolutions outside what a map can be made at are refused before any work.

Too coarse: a cell wider than a tenth of the farthest return mapped (GridConfig.max_range_m) leaves
a scan under 20 cells across. Before, orchard-map of the 20 s orchard-rows bag (seed 0) with its
ground-truth poses and mapping.grid.resolution_m 1000 ran 200 scans for 85 s and wrote a map of 4
occupied cells and 0 free ones, exit 0.
"""

import pytest
from typer.testing import CliRunner

from mapping.config import GridConfig

COARSE = ("orchard-map: error: mapping.grid: grid resolution_m 1000 is coarser than a tenth of max_range_m 25 (a scan "
          "would span under 20 cells, too few to map anything): use 2.5 m or finer")


def _config(tmp_path, text):
    path = tmp_path / "config.yaml"
    path.write_text(text)
    return path


def test_orchard_map_refuses_a_kilometre_grid_before_reading_the_bag(tmp_path):
    from slam.cli import map_app

    config = _config(tmp_path, "mapping:\n  grid:\n    resolution_m: 1000\n")
    result = CliRunner().invoke(map_app, [str(tmp_path / "bag"), "--config", str(config), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == COARSE
    assert not (tmp_path / "out").exists()


def test_the_coarsest_grid_is_a_tenth_of_the_range():
    GridConfig(resolution_m=2.5)
    GridConfig(resolution_m=0.5, max_range_m=5.0)
    with pytest.raises(ValueError, match=r"use 0.5 m or finer$"):
        GridConfig(resolution_m=0.51, max_range_m=5.0)
