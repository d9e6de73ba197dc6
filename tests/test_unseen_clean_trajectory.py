"""orchard-clean-map --trajectory with poses that all lie off the map (another frame, another
site): before, the poses were dropped without a word and the leak and boundary passes ran as if no
trajectory had been given (exit 0). Now the command refuses, naming the file and the map's extent."""

import numpy as np
from typer.testing import CliRunner

from datasets.map_io import load_map, save_map
from datasets.records import OccupancyGrid
from mapping.cli import clean_map_app

runner = CliRunner()


def room(tmp_path):
    """A 4 x 4 m room of 0.1 m cells, origin (-1, -1) m: walls, free inside."""
    cells = np.zeros((40, 40), np.int8)
    cells[[0, -1], :] = cells[:, [0, -1]] = 100
    path = tmp_path / "map.yaml"
    save_map(OccupancyGrid(cells, 0.1, (-1.0, -1.0), "map"), path)
    return path


def tum(path, xy):
    path.write_text("".join(f"{i} {x} {y} 0 0 0 0 1\n" for i, (x, y) in enumerate(xy)))
    return path


def test_a_trajectory_wholly_off_the_map_is_refused(tmp_path):
    far = tum(tmp_path / "far.tum", [(50.0, 50.0), (51.0, 50.0)])
    result = runner.invoke(clean_map_app, [str(room(tmp_path)), "-o", str(tmp_path / "out.yaml"), "--trajectory", str(far)])
    assert result.exit_code == 1
    assert result.output.strip() == (
        f"orchard-clean-map: error: trajectory {far}: none of its 2 poses lies on the map "
        "(x -1.00..3.00 m, y -1.00..3.00 m); is it in the map's frame?")
    assert not (tmp_path / "out.yaml").exists()


def test_a_trajectory_on_the_map_is_used(tmp_path):
    near = tum(tmp_path / "near.tum", [(0.5, 0.5), (1.5, 1.5), (60.0, 0.0)])
    result = runner.invoke(clean_map_app, [str(room(tmp_path)), "-o", str(tmp_path / "out.yaml"), "--trajectory", str(near)])
    assert result.exit_code == 0, result.output
    cleaned = load_map(tmp_path / "out.yaml")
    assert (cleaned.data[5:35, 5:35] == 0).all()
