"""orchard-map with a grid resolution too fine for the machine's memory is refused before any work.

Before, resolution_m 0.001 on an 8 s orchard-rows bag ran the odometry, then grew the grid until
the kernel killed the process (23.8 GB resident after 131 s on a 23 GB machine): no line, no map,
exit -9. A scan reaching max_range_m 25 m takes a 70 x 70 m square of cells (with the growth
margin), 70001 x 70001 of them at 1 mm.

A grid cell holds 8 bytes (float32 log-odds, uint16 hit and miss counts), 12 while the grid grows
(one array copied at a time); before, 13 (an observed flag, int32 counts), 26 while it grew.
"""

import numpy as np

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
        "about the sensor, grow_margin_m 10 beyond) 70001 x 70001 cells, 58.8 GB while the grid grows (12 bytes a cell: "
        "8 held, 4 copied); 8.0 GB of memory is available: use 0.0028 m or coarser, or a shorter max_range_m")
    assert not (tmp_path / "out").exists()


def test_the_resolution_it_names_and_the_default_pass(monkeypatch):
    from slam.cli import _refuse_grid_beyond_memory

    monkeypatch.setattr("datasets.memory.available_bytes", lambda: 8 * GB)
    _refuse_grid_beyond_memory(GridConfig(resolution_m=0.0028))  # 25k cells a side: 7.50 GB
    _refuse_grid_beyond_memory(GridConfig())                     # 0.05 m: 24 MB
    with pytest.raises(ConfigError, match=r"use 0.0028 m or coarser"):
        _refuse_grid_beyond_memory(GridConfig(resolution_m=0.0027))


def test_a_shorter_range_is_the_other_way_out(monkeypatch):
    from slam.cli import _refuse_grid_beyond_memory

    monkeypatch.setattr("datasets.memory.available_bytes", lambda: 8 * GB)
    _refuse_grid_beyond_memory(GridConfig(resolution_m=0.001, max_range_m=5.0, grow_margin_m=1.0))  # 12k cells: 1.7 GB


def test_a_grid_no_machine_holds_is_refused_on_this_one():
    from slam.cli import _refuse_grid_beyond_memory

    with pytest.raises(ConfigError, match=r"7000001 x 7000001 cells, 588000.2 GB while the grid grows"):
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


def _observed_square(side_m, resolution_m=0.01):
    """A grid that has seen a `side_m` square once: a fan of 720 beams from its centre."""
    from mapping.grid import LogOddsGrid

    grid = LogOddsGrid(GridConfig(resolution_m=resolution_m, grow_margin_m=0.0, max_free_range_m=side_m))
    angles = np.linspace(-np.pi, np.pi, 720, endpoint=False)
    reach = side_m / 2 / np.maximum(np.abs(np.cos(angles)), np.abs(np.sin(angles)))
    ends = np.column_stack([np.cos(angles), np.sin(angles)]) * reach[:, None]
    grid.integrate([0.0, 0.0], angles, reach - resolution_m, ends)
    return grid


def test_a_grid_cell_holds_eight_bytes():
    grid = _observed_square(4.0)
    cells = grid.log_odds.size
    assert cells > 160_000
    assert grid.log_odds.nbytes + grid.hits.nbytes + grid.misses.nbytes == 8 * cells
    assert "observed" not in vars(grid) and grid.observed.sum() > 0.95 * cells


def test_counts_widen_before_they_could_overflow_and_keep_their_values():
    grid = _observed_square(1.0)
    cell = tuple(np.argwhere(grid.hits == 1)[0])
    grid.hits[cell] = 65535
    grid.observations = 65535  # as if every one of them had hit it
    grid.merge(_observed_square(1.0))
    assert grid.hits.dtype == np.uint32 and grid.hits[cell] == 65536 and grid.observations == 65536


def test_the_export_of_a_fine_grid_holds_no_temporary_of_the_whole_crop():
    import tracemalloc

    from mapping.builder import MapBuilder

    builder = MapBuilder()
    builder.log_odds = _observed_square(30.0)  # 3000 x 3000 cells
    cells = builder.log_odds.log_odds.size
    tracemalloc.start()
    grid, hits, weak = builder.finish()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # the map (int8), its hit counts (uint16) and weak cells (bool), and one band's temporaries;
    # before, 13 bytes a cell (int32 counts, float64 hit shares, bool masks of the whole crop)
    assert grid.data.size == hits.size == weak.size >= 0.99 * cells
    assert peak < 4 * cells + 30e6, peak / cells
    assert builder.log_odds.log_odds.size == 0  # released: what follows holds the map, not the grid too
