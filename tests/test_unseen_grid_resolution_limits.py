"""Grid resolutions outside what a map can be made at are refused before any work.

Too coarse: a cell wider than a tenth of the farthest return mapped (GridConfig.max_range_m) leaves
a scan under 20 cells across. Before, orchard-map of the 20 s orchard-rows bag (seed 0) with its
ground-truth poses and mapping.grid.resolution_m 1000 ran 200 scans for 85 s and wrote a map of 4
occupied cells and 0 free ones, exit 0.

Too fine for the 2D SLAM's memory: the scan matcher's likelihood field of the square one scan may
reach, one held while the next is built. Before, orchard-map of the shared intel.clf.bz2 with
slam2d.resolution_m 0.001 (no --poses) ran until the kernel killed it, or under a 6 GB address-space
limit ended after 48 s in 'out of memory: Unable to allocate 1.50 GiB ... shape (2, 5239, 19196)'.
"""

import pytest
from typer.testing import CliRunner

from datasets.errors import ConfigError
from mapping.config import GridConfig
from slam.slam2d_config import Slam2dConfig
from test_carmen import small_log

GB = 1e9
FINE_2D = ("orchard-map: error: slam2d.resolution_m 0.001 makes the 52 x 52 m one scan may reach (max_range_m 25 about the "
           "laser, 1 m margin) 52001 x 52001 cells, 154.1 GB for the scan matcher's likelihood fields (57 bytes a cell: one "
           "held, one built); 8.0 GB of memory is available: use 0.0044 m or coarser, or a shorter slam2d.max_range_m")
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


def test_orchard_map_of_a_carmen_log_refuses_a_millimetre_slam2d_grid_on_8_gb(tmp_path, monkeypatch):
    from slam.cli import map_app

    monkeypatch.setattr("datasets.memory.available_bytes", lambda: 8 * GB)
    (tmp_path / "small.log").write_text(small_log())
    config = _config(tmp_path, "slam2d:\n  resolution_m: 0.001\n")
    result = CliRunner().invoke(map_app, [str(tmp_path / "small.log"), "--config", str(config), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == FINE_2D


def test_the_slam2d_resolution_it_names_and_the_default_pass(monkeypatch):
    from slam.slam2d_pipeline import refuse_fields_beyond_memory

    monkeypatch.setattr("datasets.memory.available_bytes", lambda: 8 * GB)
    refuse_fields_beyond_memory(Slam2dConfig(resolution_m=0.0044))  # 11.8k cells a side: 7.95 GB
    refuse_fields_beyond_memory(Slam2dConfig())                     # 0.05 m: 62 MB
    refuse_fields_beyond_memory(Slam2dConfig(resolution_m=0.001, max_range_m=4.0))  # 10k cells: 5.7 GB
    with pytest.raises(ConfigError, match=r"use 0.0044 m or coarser"):
        refuse_fields_beyond_memory(Slam2dConfig(resolution_m=0.0043))
