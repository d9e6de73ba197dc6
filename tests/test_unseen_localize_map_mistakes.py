"""orchard-localize on a map read wrongly. Before: a map_saver image (0 occupied, 254 free) with
`mode: raw` in its YAML loaded with no occupied cell (raw takes pixel values 0-100 as percentages:
0 is free, 254 unknown), and the run ended exit 0 without a word: 150 of 150 scans lost, position
RMSE over all scans 7.7 m (15 s orchard-rows bag, seed 23). A map whose resolution was written twice
its size gave 200 of 200 scans lost, RMSE 46 m (20 s bag, seed 0; 0.039 m with the right map), exit 0,
no word either."""

import json
import subprocess
import sys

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


def localize(*args):
    return subprocess.run([sys.executable, "-c", "from slam.cli import localize_main; localize_main()",
                           *map(str, args)], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def sim_run():
    from datasets.sim import cached_run

    return cached_run("orchard-rows", 20.0, 0)  # the bag tests/test_odometry_pipeline.py uses


def test_a_run_lost_on_every_scan_says_so(sim_run, tmp_path):
    doubled = edited_map(sim_run / "ground_truth_map.yaml", tmp_path, resolution=0.1)  # the orchard drawn twice its size
    done = localize(sim_run / "bag", "--map", doubled, "--initial-pose", "-3,2,0", "--scan-topic", "/scan",
                    "-o", tmp_path / "out", "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["lost_scans"] == summary["scans"] == 200
    assert done.stderr.strip().splitlines() == [
        "orchard-localize: warning: the filter was lost on all 200 scans: no pose in the map fits them (is it the map "
        "of this site, at its resolution, and the start right?)"]


def test_the_right_map_gives_no_warning(sim_run, tmp_path):
    done = localize(sim_run / "bag", "--map", sim_run / "ground_truth_map.yaml", "--initial-pose", "-3,2,0",
                    "--scan-topic", "/scan", "--ground-truth", sim_run / "ground_truth.tum", "-o", tmp_path / "out", "--json")
    assert done.returncode == 0 and done.stderr.strip() == "", done.stderr
    summary = json.loads(done.stdout)
    assert summary["lost_scans"] == 0 and summary["position_rmse_m"] < 0.1
