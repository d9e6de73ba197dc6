"""orchard-clean-map MAP -o OUT where OUT's files are the input map's own: before, `-o map.yaml`
replaced map.yaml and map.pgm by the cleaned map (exit 0), and the map it was cleaned from was
gone; a.yaml whose image is b.png, cleaned into b.yaml, had its image replaced by the before/after
picture. Now the command refuses, naming the file it would have overwritten."""

import cv2
import numpy as np
from typer.testing import CliRunner

from datasets.map_io import load_map, save_map
from datasets.records import OccupancyGrid
from mapping.cli import clean_map_app

runner = CliRunner()


def room(tmp_path, name="map.yaml"):
    """A 4 x 4 m room of 0.1 m cells: walls, free inside, one 2 x 2 m box."""
    cells = np.zeros((40, 40), np.int8)
    cells[[0, -1], :] = cells[:, [0, -1]] = 100
    cells[15:25, 15:25] = 100
    path = tmp_path / name
    save_map(OccupancyGrid(cells, 0.1, (0.0, 0.0), "map"), path)
    return path


def test_cleaning_a_map_into_its_own_file_is_refused_and_the_map_kept(tmp_path):
    path = room(tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    result = runner.invoke(clean_map_app, [str(path), "-o", str(path)])
    assert result.exit_code == 1
    assert result.output.strip() == (
        f"orchard-clean-map: error: output {path} would overwrite the input map {path}: give another name")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_an_output_whose_picture_is_the_input_image_is_refused(tmp_path):
    path = room(tmp_path, "a.yaml")
    (tmp_path / "a.pgm").rename(tmp_path / "b.png")
    cv2.imwrite(str(tmp_path / "b.png"), cv2.imread(str(tmp_path / "b.png"), cv2.IMREAD_UNCHANGED))
    path.write_text(path.read_text().replace("a.pgm", "b.png"))
    image = (tmp_path / "b.png").read_bytes()
    result = runner.invoke(clean_map_app, [str(path), "-o", str(tmp_path / "b.yaml")])
    assert result.exit_code == 1
    assert result.output.strip() == (
        f"orchard-clean-map: error: output {tmp_path / 'b.yaml'} would overwrite the input map {tmp_path / 'b.png'}: give another name")
    assert (tmp_path / "b.png").read_bytes() == image


def test_cleaning_into_another_name_beside_it_still_works(tmp_path):
    path = room(tmp_path)
    result = runner.invoke(clean_map_app, [str(path), "-o", str(tmp_path / "map_clean.yaml")])
    assert result.exit_code == 0, result.output
    cleaned = load_map(tmp_path / "map_clean.yaml")
    assert cleaned.shape == (40, 40) and (cleaned.data[16:24, 16:24] == 100).all()
