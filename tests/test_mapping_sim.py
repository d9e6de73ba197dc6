"""Maps of a simulated orchard against the simulator's ground-truth map and tree list.

A 3-row, 15 m block driven end to end (about 74 s, generated once into the cache), mapped from
every 2nd scan with the ground-truth poses (a mapping-only test: odometry is judged elsewhere).
Occupied cells match within 0.10 m at 0.05 m resolution.
"""

import numpy as np
import pytest
import yaml

from datasets.map_io import load_map
from datasets.trajectory_io import read_tum
from mapping.quality import compare_maps, trunk_recall
from slam.map_pipeline import MapPipelineConfig, build_map

MATCH_M = 0.10


@pytest.fixture(scope="module")
def mapped(tmp_path_factory):
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", None, 0, world={"rows": 3, "row_length_m": 15.0})
    out = tmp_path_factory.mktemp("orchard-map")
    summary = build_map(run / "bag", out, MapPipelineConfig(scan_stride=2), poses=run / "ground_truth.tum")
    world = yaml.safe_load((run / "world.yaml").read_text())["world"]
    return run, out, summary, world, load_map(run / "ground_truth_map.yaml")


def inside_fence(grid, world, margin_m=0.5):
    x0, y0, x1, y1 = world["fence_bounds_xy_m"]
    xy = grid.grid_to_world(np.indices(grid.shape).reshape(2, -1).T).reshape(grid.shape + (2,))
    return (xy[..., 0] > x0 + margin_m) & (xy[..., 0] < x1 - margin_m) & (xy[..., 1] > y0 + margin_m) & \
        (xy[..., 1] < y1 - margin_m)


def test_orchard_map_writes_its_result_files(mapped):
    _, out, summary, _, _ = mapped
    for name in ("map.yaml", "map.pgm", "map_clean.yaml", "map_clean.pgm", "trajectory.tum", "map.pcd", "map.png",
                 "config.yaml", "summary.json"):
        assert (out / name).is_file(), name
    assert summary["scans_mapped"] >= 300 and summary["frame"] == "map"
    assert len(read_tum(out / "trajectory.tum")) == summary["scans_mapped"]


def test_every_trunk_is_in_the_cleaned_map(mapped):
    _, out, _, world, _ = mapped
    trees = world["trees"]
    found = trunk_recall(load_map(out / "map_clean.yaml"), [t["xy"] for t in trees],
                         [t["trunk_radius_m"] for t in trees], MATCH_M)
    assert found["trunks"] >= 15
    assert found["recall"] >= 0.95, found


def test_occupied_cells_of_the_cleaned_map_are_real_structure(mapped):
    _, out, _, _, truth = mapped
    quality = compare_maps(load_map(out / "map_clean.yaml"), truth, MATCH_M)
    assert quality["precision"] >= 0.95, quality
    assert quality["free_accuracy"] >= 0.97 and quality["known_share"] >= 0.95, quality


def test_occupied_cell_f1_reaches_0_9_after_cleanup(mapped):
    _, out, _, world, truth = mapped
    quality = compare_maps(load_map(out / "map_clean.yaml"), truth, MATCH_M)
    assert quality["f1"] >= 0.9, quality
    assert compare_maps(load_map(out / "map_clean.yaml"), truth, MATCH_M, inside_fence(truth, world))["f1"] >= 0.9
