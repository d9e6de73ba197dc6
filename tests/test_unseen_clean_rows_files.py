"""orchard-clean-map's row files belong to the map they were found on. Before, every run wrote
rows.csv / rows.geojson into OUT's folder, so cleaning a second map into the same folder replaced
the first map's rows without a word (its summary still named them). Now they are OUT_rows.csv /
OUT_rows.geojson: replaced when OUT is, never another output's, and refused like OUT when they
would overwrite an input."""

import json

import numpy as np
from typer.testing import CliRunner

from datasets.map_io import load_map, save_map
from datasets.records import OccupancyGrid
from mapping.cli import clean_map_app

runner = CliRunner()
ROWS = {"rows": 3, "row_length_m": 15.0}


def orchard_map(tmp_path):
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", None, 0, world=ROWS)
    path = tmp_path / "orchard.yaml"
    save_map(load_map(run / "ground_truth_map.yaml"), path)
    return path


def room_map(tmp_path):
    cells = np.zeros((40, 40), np.int8)
    cells[[0, -1], :] = cells[:, [0, -1]] = 100
    path = tmp_path / "room.yaml"
    save_map(OccupancyGrid(cells, 0.1, (0.0, 0.0), "map"), path)
    return path


def clean(map_yaml, out_yaml, *extra):
    result = runner.invoke(clean_map_app, [str(map_yaml), "-o", str(out_yaml), "--json", *extra])
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


def test_a_second_map_cleaned_into_the_same_folder_keeps_the_first_ones_rows(tmp_path):
    out = tmp_path / "out"
    first = clean(orchard_map(tmp_path), out / "orchard_clean.yaml")
    second = clean(room_map(tmp_path), out / "room_clean.yaml")
    assert first["rows"]["rows"] == 3 and second["rows"]["rows"] == 0
    assert len(open(first["rows_csv"]).read().splitlines()) == 1 + 3
    assert len(json.loads(open(first["rows_geojson"]).read())["features"]) == 2 * 3
    assert len(open(second["rows_csv"]).read().splitlines()) == 1
    assert first["rows_csv"] == str(out / "orchard_clean_rows.csv")
    assert second["rows_geojson"] == str(out / "room_clean_rows.geojson")


def keep_out_zones(path):
    path.write_text(json.dumps({"type": "FeatureCollection", "features": [
        {"type": "Feature", "properties": {"zone": "keep_out"},
         "geometry": {"type": "Polygon", "coordinates": [[[1, 1], [2, 1], [2, 2], [1, 2], [1, 1]]]}}]}))
    return path


def test_keep_out_zones_named_rows_geojson_beside_the_output_are_kept(tmp_path):
    zones = keep_out_zones(tmp_path / "rows.geojson")  # before: replaced by the (empty) rows found
    before = zones.read_bytes()
    summary = clean(room_map(tmp_path), tmp_path / "clean.yaml", "--polygons", str(zones))
    assert summary["passes"]["zones"] == 11 * 11  # the 1 x 1 m square's cells of 0.1 m, its edges included
    assert zones.read_bytes() == before


def test_row_files_that_would_overwrite_the_keep_out_zones_are_refused(tmp_path):
    room = room_map(tmp_path)
    zones = keep_out_zones(tmp_path / "clean_rows.geojson")
    before = zones.read_bytes()
    result = runner.invoke(clean_map_app, [str(room), "-o", str(tmp_path / "clean.yaml"), "--polygons", str(zones)])
    assert result.exit_code == 1
    assert result.output.strip() == (f"orchard-clean-map: error: output {tmp_path / 'clean.yaml'} would overwrite "
                                     f"the input zones {zones}: give another name")
    assert zones.read_bytes() == before and not (tmp_path / "clean.yaml").exists()
