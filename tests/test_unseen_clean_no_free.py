"""orchard-clean-map on a map without a single free cell (all unknown, all occupied, or a map read
with its free threshold or negate wrong): before, every pass found nothing to do and the map was
written back unchanged with a summary of zeros, exit 0, as if it had been cleaned. Now the command
refuses in one line, counting the cells, and writes nothing."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from datasets.map_io import load_map, save_map
from datasets.records import OccupancyGrid
from mapping.cli import clean_map_app

runner = CliRunner()


def saved(tmp_path, cells) -> str:
    path = tmp_path / "map.yaml"
    save_map(OccupancyGrid(np.asarray(cells, np.int8), 0.1, (0.0, 0.0), "map"), path)
    return path


@pytest.mark.parametrize("fill, unknown, occupied", [(-1, 2400, 0), (100, 0, 2400)])
def test_a_map_without_free_cells_is_refused_and_nothing_written(tmp_path, fill, unknown, occupied):
    path = saved(tmp_path, np.full((40, 60), fill))
    result = runner.invoke(clean_map_app, [str(path), "-o", str(tmp_path / "out.yaml")])
    assert result.exit_code == 1
    assert result.output.strip() == (
        f"orchard-clean-map: error: map {path} has no free cells ({unknown} unknown, {occupied} occupied): "
        "nothing to clean; are its free_thresh and negate right?")
    assert not list(tmp_path.glob("out*"))


def test_a_map_with_one_free_cell_is_cleaned(tmp_path):
    cells = np.full((40, 60), 100)
    cells[20, 30] = 0
    result = runner.invoke(clean_map_app, [str(saved(tmp_path, cells)), "-o", str(tmp_path / "out.yaml"), "--json"])
    assert result.exit_code == 0, result.output
    # the free cell is a one-cell hole in the walls, under the gap size: the gap pass fills it
    summary = json.loads(result.output)
    assert summary["passes"]["gaps"] == 1 and summary["after"] == {"occupied": 2400, "free": 0, "unknown": 0}
    cleaned = load_map(tmp_path / "out.yaml")
    assert cleaned.shape == (40, 60) and cleaned.resolution_m == 0.1 and (cleaned.data == 100).all()
