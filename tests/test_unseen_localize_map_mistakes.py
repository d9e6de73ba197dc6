"""orchard-localize on a map read wrongly. Before: a map_saver image (0 occupied, 254 free) with
`mode: raw` in its YAML loaded with no occupied cell (raw takes pixel values 0-100 as percentages:
0 is free, 254 unknown), and the run ended exit 0 without a word: 150 of 150 scans lost, position
RMSE over all scans 7.7 m (15 s orchard-rows bag, seed 23)."""

import pytest
import yaml

from slam.errors import SlamError
from slam.localize_pipeline import load_localization_map
from test_localize_cli import room_run


@pytest.fixture(scope="module")
def room(tmp_path_factory):
    return room_run(tmp_path_factory.mktemp("room"))


def edited_map(map_yaml, folder, **changes):
    doc = {**yaml.safe_load(map_yaml.read_text()), **changes}
    doc["image"] = str(map_yaml.parent / doc["image"])
    out = folder / "edited.yaml"
    out.write_text(yaml.safe_dump(doc))
    return out


def test_a_map_saver_image_read_as_raw_is_refused_with_the_mode_it_needs(room, tmp_path):
    _, map_yaml, _ = room
    raw = edited_map(map_yaml, tmp_path, mode="raw")
    with pytest.raises(SlamError) as refused:
        load_localization_map(raw)
    # the room's 160 x 240 cells: its walls and boxes (0 in the image) read as free, the rest unknown
    assert str(refused.value) == (
        f"map {raw}: no cell is occupied (2176 free, 36224 not free): scans have nothing to be matched against; "
        "mode raw reads pixel values 0-100 as occupancy percentages, a map_saver image (0 occupied, 254 free, "
        "205 unknown) is mode trinary")


def test_a_map_without_obstacles_in_trinary_mode_is_refused_without_the_hint(room, tmp_path):
    _, map_yaml, _ = room
    empty = edited_map(map_yaml, tmp_path, occupied_thresh=1.0)  # no pixel is darker than black: walls unknown
    with pytest.raises(SlamError) as refused:
        load_localization_map(empty)
    assert str(refused.value) == (f"map {empty}: no cell is occupied (36224 free, 2176 not free): scans have nothing "
                                  "to be matched against")
