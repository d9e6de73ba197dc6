"""orchard-map with a grid resolution too fine for the machine's memory is refused before any work.

Before, resolution_m 0.001 on an 8 s orchard-rows bag ran the odometry, then grew the grid until
the kernel killed the process (23.8 GB resident after 131 s on a 23 GB machine): no line, no map,
exit -9. A scan reaching max_range_m 25 m takes a 70 x 70 m square of cells (with the growth
margin), 70001 x 70001 of them at 1 mm.
"""

import pytest
from typer.testing import CliRunner

from datasets.errors import ConfigError
from mapping.config import GridConfig

GB = 1e9


def _config(tmp_path, resolution_m):
    path = tmp_path / "config.yaml"
    path.write_text(f"mapping:\n  grid:\n    resolution_m: {resolution_m}\n")
    return path


def test_orchard_map_refuses_a_millimetre_grid_on_8_gb_before_reading_the_bag(tmp_path, monkeypatch):
    from slam.cli import map_app

    monkeypatch.setattr("datasets.memory.available_bytes", lambda: 8 * GB)
    result = CliRunner().invoke(map_app, [str(tmp_path / "bag"), "--config", str(_config(tmp_path, 0.001)),
                                          "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        "orchard-map: error: mapping.grid.resolution_m 0.001 makes the 70 x 70 m one scan may reach (max_range_m 25 "
        "about the sensor, grow_margin_m 10 beyond) 70001 x 70001 cells, 127.4 GB while the grid grows (13 bytes a "
        "cell, twice); 8.0 GB of memory is available: use 0.004 m or coarser, or a shorter max_range_m")
    assert not (tmp_path / "out").exists()


def test_the_resolution_it_names_and_the_default_pass(monkeypatch):
    from slam.cli import _refuse_grid_beyond_memory

    monkeypatch.setattr("datasets.memory.available_bytes", lambda: 8 * GB)
    _refuse_grid_beyond_memory(GridConfig(resolution_m=0.004))  # 17.5k cells a side: 7.96 GB
    _refuse_grid_beyond_memory(GridConfig())                    # 0.05 m: 51 MB
    with pytest.raises(ConfigError, match=r"use 0.004 m or coarser"):
        _refuse_grid_beyond_memory(GridConfig(resolution_m=0.0039))


def test_a_shorter_range_is_the_other_way_out(monkeypatch):
    from slam.cli import _refuse_grid_beyond_memory

    monkeypatch.setattr("datasets.memory.available_bytes", lambda: 8 * GB)
    _refuse_grid_beyond_memory(GridConfig(resolution_m=0.001, max_range_m=5.0, grow_margin_m=1.0))  # 12k cells: 3.7 GB


def test_a_grid_no_machine_holds_is_refused_on_this_one():
    from slam.cli import _refuse_grid_beyond_memory

    with pytest.raises(ConfigError, match=r"7000001 x 7000001 cells, 1274000.4 GB while the grid grows"):
        _refuse_grid_beyond_memory(GridConfig(resolution_m=1e-5))


def test_memory_that_runs_out_anyway_is_said_so_not_called_an_internal_error(tmp_path, monkeypatch):
    # 2D SLAM's submaps at slam2d.resolution_m 0.001 on the Intel log under a 6 GB address-space limit:
    # 'internal error (MemoryError: Unable to allocate ...); rerun with ORCHARD_DEBUG=1 for details'.
    from slam.cli import map_app

    def allocate(*args, **kwargs):
        raise MemoryError("Unable to allocate 1.50 GiB for an array with shape (2, 5239, 19196) and data type float64")

    monkeypatch.setattr("slam.map_pipeline.build_map", allocate)
    log = tmp_path / "intel.clf"
    log.write_text("")
    result = CliRunner().invoke(map_app, [str(log), "-o", str(tmp_path / "out")])
    assert result.exit_code == 1
    assert result.output.strip().splitlines()[-1] == (
        "orchard-map: error: out of memory: Unable to allocate 1.50 GiB for an array with shape (2, 5239, 19196) and "
        "data type float64 (a grid resolution or an input too large for this machine?)")
