"""orchard-map with a grid resolution too fine for the machine's memory is refused before any work,
and a fine grid holds its cells and little else.

Before, resolution_m 0.001 on an 8 s orchard-rows bag ran the odometry, then grew the grid until
the kernel killed the process (23.8 GB resident after 131 s on a 23 GB machine): no line, no map,
exit -9. A scan reaching max_range_m 25 m takes a 70 x 70 m square of cells (with the growth
margin), 70001 x 70001 of them at 1 mm.

A grid cell holds 8 bytes (float32 log-odds, uint16 hit and miss counts); before, 13 (an observed
flag, int32 counts). The grid is held in tiles where observations fall; before, in arrays grown
with a 10 m margin, 2.15 times the map's cells on the 20 s orchard-rows bag at 0.01 m (17 bytes a
map cell at the peak).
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
        "orchard-map: error: mapping.grid.resolution_m 0.001 makes the 50 x 50 m one scan may reach (max_range_m 25 "
        "about the sensor) 50001 x 50001 cells, 20.0 GB (8 bytes a cell); 8.0 GB of memory is available: use "
        "0.0016 m or coarser, or a shorter max_range_m")
    assert not (tmp_path / "out").exists()


def test_the_resolution_it_names_and_the_default_pass(monkeypatch):
    from slam.cli import _refuse_grid_beyond_memory

    monkeypatch.setattr("datasets.memory.available_bytes", lambda: 8 * GB)
    _refuse_grid_beyond_memory(GridConfig(resolution_m=0.0016))  # 31k cells a side: 7.81 GB
    _refuse_grid_beyond_memory(GridConfig())                     # 0.05 m: 8 MB
    with pytest.raises(ConfigError, match=r"use 0.0016 m or coarser"):
        _refuse_grid_beyond_memory(GridConfig(resolution_m=0.0015))


def test_a_shorter_range_is_the_other_way_out(monkeypatch):
    from slam.cli import _refuse_grid_beyond_memory

    monkeypatch.setattr("datasets.memory.available_bytes", lambda: 8 * GB)
    _refuse_grid_beyond_memory(GridConfig(resolution_m=0.001, max_range_m=5.0))  # 10k cells: 0.8 GB


def test_a_grid_no_machine_holds_is_refused_on_this_one():
    from slam.cli import _refuse_grid_beyond_memory

    with pytest.raises(ConfigError, match=r"5000001 x 5000001 cells, 200000.1 GB \(8 bytes"):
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


def test_a_grid_cell_holds_eight_bytes_in_tiles_where_the_observations_fell():
    from mapping.tile_pool import TILE

    grid = _observed_square(10.0)  # 1001 x 1001 cells about the origin: tiles -2..1 a side
    assert grid.nbytes == 8 * 16 * TILE * TILE
    assert grid.observed.sum() > 0.95 * 1001 * 1001
    assert grid.to_occupancy_grid(border_cells=0).shape == (1001, 1001)


def test_counts_widen_before_they_could_overflow_and_keep_their_values():
    grid = _observed_square(1.0)
    peak = int(grid.hits.max())
    for _ in range(16):  # each merge doubles every count: 65536 observations
        grid.merge(grid)
    assert grid.hits.dtype == np.uint32 and int(grid.hits.max()) == peak * 65536 and grid.observations == 65536


_PEAK_SCRIPT = """
import re, sys
import numpy as np
from mapping.builder import MapBuilder
from mapping.config import GridConfig, MappingConfig


def rss_kb(key):
    return int(re.search(key + r":\\s+(\\d+)", open("/proc/self/status").read()).group(1))


def observe(builder, x):
    # a 360 degree fan between two walls 5 m either side of the lane, as a robot driving a row
    angles = np.linspace(-np.pi, np.pi, 2880, endpoint=False)
    reach = np.minimum(5.0 / np.maximum(np.abs(np.sin(angles)), 1e-9), 6.0)
    ends = np.column_stack([x + reach * np.cos(angles), reach * np.sin(angles)])
    builder.log_odds.integrate([x, 0.0], angles, reach - 0.01, ends)
    builder.scans += 1


builder = MapBuilder(MappingConfig(grid=GridConfig(resolution_m=0.01)))
observe(builder, 0.0)
builder.finish()  # compiled, imported, warmed
builder = MapBuilder(MappingConfig(grid=GridConfig(resolution_m=0.01)))
open("/proc/self/clear_refs", "w").write("5")  # the peak from here on
before = rss_kb("VmRSS")
for x in np.arange(0.0, 30.0, 1.0):
    observe(builder, x)
grid, hits, weak = builder.finish()
print(grid.data.size, (rss_kb("VmHWM") - before) * 1024)
"""


def test_a_fine_grid_and_its_export_peak_at_about_nine_bytes_a_map_cell():
    # 30 fans 1 m apart down a 10 m wide lane at 0.01 m (4.2M map cells): 9.3 bytes a map cell.
    # Before: the grid's arrays with their 10 m margin, 38.4 bytes a map cell at the peak.
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", _PEAK_SCRIPT], capture_output=True, text=True, check=True)
    cells, peak_bytes = (int(v) for v in done.stdout.split())
    assert 4.1e6 < cells < 4.3e6
    assert peak_bytes / cells < 10.0, peak_bytes / cells


def test_the_evidence_file_is_numpys_written_without_an_int32_copy_of_the_counts(tmp_path):
    import tracemalloc

    from mapping.evidence import read_evidence, write_evidence

    rng = np.random.default_rng(5)
    hits = np.zeros((4096, 4096), np.uint16)
    hits[rng.integers(0, 4096, 20000), rng.integers(0, 4096, 20000)] = rng.integers(1, 70, 20000)
    weak = hits == 3
    np.savez_compressed(tmp_path / "numpy.npz", hits=hits.astype(np.int32), weak=weak)
    tracemalloc.start()
    write_evidence(tmp_path / "map_evidence.npz", hits, weak)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert (tmp_path / "map_evidence.npz").read_bytes() == (tmp_path / "numpy.npz").read_bytes()
    assert peak < 0.75 * hits.size, peak / hits.size  # before: 4 bytes a cell, the int32 copy
    got_hits, got_weak = read_evidence(tmp_path / "map_evidence.npz", hits.shape)
    assert np.array_equal(got_hits, hits) and np.array_equal(got_weak, weak)


def test_the_export_of_a_fine_grid_holds_no_temporary_of_the_whole_crop():
    import tracemalloc

    from mapping.builder import MapBuilder

    builder = MapBuilder()
    builder.log_odds = _observed_square(30.0)  # 3001 x 3001 cells
    tracemalloc.start()
    grid, hits, weak = builder.finish()
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    # the map (int8), its hit counts (uint16) and weak cells (bool), and one band's temporaries;
    # before, 13 bytes a cell (int32 counts, float64 hit shares, bool masks of the whole crop)
    cells = grid.data.size
    assert hits.size == weak.size == cells >= 3021 * 3021  # the square and the map's border
    assert peak < 4 * cells + 30e6, peak / cells
    assert builder.log_odds.nbytes == 0  # released: what follows holds the map, not the grid too
