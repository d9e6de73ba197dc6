"""Tree rows and the orchard cleanup on noisy copies of simulated ground-truth orchard maps, and
the rows of a map built from a simulated bag.

The maps are the simulator's ground truth (3 rows of 15 m, seed 0; 4 rows of 30 m, seed 1;
generated once into the cache). Noise: blobs of 1 x 1 to 3 x 3 cells in the lanes and
headlands, each more than 0.3 m from structure and off the rows. The built map is `orchard-map`'s
of the 4-row world's bag: its blobs scatter across the rows more than the ground truth's.
"""

import numpy as np
import pytest
import yaml
from scipy import ndimage

from datasets.map_io import load_map
from datasets.records import OccupancyGrid
from mapping.cleanup import clean_map
from mapping.config import CleanupConfig
from mapping.quality import trunk_recall
from mapping.rows import detect_rows

WORLDS = {"3 rows": (0, {"rows": 3, "row_length_m": 15.0}), "4 rows": (1, {"rows": 4, "row_length_m": 30.0})}


@pytest.fixture(scope="module", params=list(WORLDS))
def orchard(request):
    from datasets.sim import cached_run

    seed, world = WORLDS[request.param]
    run = cached_run("orchard-rows", None, seed, world=world)
    return load_map(run / "ground_truth_map.yaml"), yaml.safe_load((run / "world.yaml").read_text())["world"]


def lane_noise(truth: OccupancyGrid, world: dict, count: int, seed: int = 0):
    """Blobs of 1..3 cells square in free space of the orchard block, > 0.3 m from structure,
    > 0.6 m from every row line (the row band is +-0.4 m) and apart from each other.
    -> noisy grid, (count, 2) blob corners xy."""
    rng = np.random.default_rng(seed)
    res = truth.resolution_m
    far = ndimage.distance_transform_edt(truth.data < 65) * res > 0.3 + 3 * res
    xy = truth.grid_to_world(np.indices(truth.shape).reshape(2, -1).T).reshape(truth.shape + (2,))
    x0, x1 = world["row_x_range_m"]
    rows_y = np.array(world["rows_y_m"])
    in_block = (xy[..., 0] > x0 - 3.0) & (xy[..., 0] < x1 + 3.0) & (xy[..., 1] > rows_y.min() - 3.0) & \
        (xy[..., 1] < rows_y.max() + 3.0)
    off_row = np.abs(xy[..., 1][..., None] - rows_y).min(axis=-1) > 0.6
    candidates = np.argwhere(far & in_block & off_row & (truth.data == 0))
    picks = candidates[rng.choice(len(candidates), 4 * count, replace=False)]
    keep = []
    for k, rc in enumerate(picks):  # at least 6 cells apart (Chebyshev), so blobs never merge
        if not keep or np.abs(picks[keep] - rc).max(axis=1).min() >= 6:
            keep.append(k)
        if len(keep) == count:
            break
    picks = picks[keep]
    data = truth.data.copy()
    sizes = rng.integers(1, 4, count)
    for (r, c), size in zip(picks, sizes):  # a few hundred blobs, each a small slice
        data[r:r + size, c:c + size] = 100
    return truth.with_data(data), truth.grid_to_world(picks)


def test_the_rows_of_a_simulated_orchard_are_found_with_their_spacing(orchard):
    truth, world = orchard
    model = detect_rows(truth)
    assert len(model.rows) == len(world["rows_y_m"])
    for row, y in zip(model.rows, sorted(world["rows_y_m"])):
        along, across = row.coordinates(np.array([[world["row_x_range_m"][0], y], [world["row_x_range_m"][1], y]]))
        assert np.abs(across).max() < 0.2
        assert row.spacing_m == pytest.approx(2.5, abs=0.2)
    assert abs(np.angle(np.exp(2j * model.heading_rad))) / 2 < np.radians(2.0)


def test_lane_blobs_go_and_every_trunk_and_true_cell_stays(orchard):
    truth, world = orchard
    noisy, centres = lane_noise(truth, world, 300)
    cleaned, report = clean_map(noisy, CleanupConfig(boundary="none", leak_width_m=0.0))
    noise = (noisy.data == 100) & (truth.data != 100)
    removed = noise & (cleaned.data != 100)
    true_cells = truth.data >= 0
    touched = ((cleaned.data != truth.data) & ~noise & true_cells).sum() / true_cells.sum()
    trees = world["trees"]
    trunks = trunk_recall(cleaned, [t["xy"] for t in trees], [t["trunk_radius_m"] for t in trees], 0.10)
    assert report["site"] == "orchard" and report["rows"]["rows"] == len(world["rows_y_m"])
    assert removed.sum() / noise.sum() >= 0.99, f"{removed.sum()} of {noise.sum()} noise cells removed"
    assert trunks["recall"] == 1.0, trunks
    assert touched < 0.005, f"{touched:.4f} of true cells changed"


def test_bad_row_tolerance_settings_are_named():
    from mapping.config import RowConfig

    with pytest.raises(ValueError, match=r"^rows max_across_share must be in \(0, 0.5\)$"):
        RowConfig(max_across_share=0.5)
    with pytest.raises(ValueError, match="^rows across_sigmas must be positive$"):
        RowConfig(across_sigmas=0.0)
    with pytest.raises(ValueError, match=r"^rows same_spacing_tolerance must be in \(0, 0.5\)$"):
        RowConfig(same_spacing_tolerance=0.0)


def test_without_rows_the_lane_rule_does_not_fire_and_says_so():
    data = np.zeros((200, 200), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    data[50:52, 50:52] = data[120:123, 80:83] = 100  # a 2 x 2 and a 3 x 3 blob, no rows
    cleaned, report = clean_map(OccupancyGrid(data, 0.05), CleanupConfig(boundary="none"))
    assert report["site"].startswith("generic") and report["passes"]["lanes"] == 0
    assert (cleaned.data[50:52, 50:52] == 100).all() and (cleaned.data[120:123, 80:83] == 100).all()


def test_a_blob_the_scans_hit_often_is_kept_even_in_a_lane(orchard):
    truth, world = orchard
    noisy, centres = lane_noise(truth, world, 20, seed=3)
    hits = np.where(noisy.data == 100, 1, 0).astype(np.int32)
    rc = noisy.world_to_grid(centres[:1])[0]
    hits[rc[0], rc[1]] = 50
    cleaned, report = clean_map(noisy, CleanupConfig(boundary="none", leak_width_m=0.0), hits=hits)
    noise = (noisy.data == 100) & (truth.data != 100)
    labels, _ = ndimage.label(noise)
    often_hit = labels == labels[rc[0], rc[1]]
    # that blob stays whole and every other one in the lanes goes (19 blobs of 1-9 cells)
    assert np.array_equal(noise & (cleaned.data == 100), often_hit)
    assert report["passes"]["lanes"] > 0


def test_orchard_clean_map_writes_the_rows_beside_its_output(orchard, tmp_path):
    import json

    from typer.testing import CliRunner

    from datasets.map_io import save_map
    from mapping.cli import clean_map_app

    truth, world = orchard
    save_map(truth, tmp_path / "map.yaml")
    result = CliRunner().invoke(clean_map_app, [str(tmp_path / "map.yaml"), "-o", str(tmp_path / "out" / "clean.yaml"),
                                                "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["site"] == "orchard" and summary["rows"]["rows"] == len(world["rows_y_m"])
    lines = (tmp_path / "out" / "clean_rows.csv").read_text().splitlines()
    assert lines[0].startswith("row,start_x,start_y,end_x,end_y,spacing_m") and len(lines) == 1 + len(world["rows_y_m"])
    features = json.loads((tmp_path / "out" / "clean_rows.geojson").read_text())["features"]
    assert sorted({f["geometry"]["type"] for f in features}) == ["LineString", "MultiPoint"]
    # clean.png: the map before and after at one pixel a cell under a 34-pixel title band, the rows
    # drawn on the second only: green lines as long as the rows, a red circle round each tree
    import cv2

    from datasets.pictures import grid_image

    picture = cv2.imread(str(tmp_path / "out" / "clean.png")).astype(int)
    h, w = truth.shape
    assert picture.shape == (34 + h, 2 * w + 10, 3)
    np.testing.assert_array_equal(picture[34:, :w], grid_image(truth))
    b, g, r = np.moveaxis(picture[34:, w + 10:], 2, 0)
    rows_m = sum(np.hypot(*(row["geometry"]["coordinates"][1][k] - row["geometry"]["coordinates"][0][k]
                             for k in (0, 1))) for row in features if row["geometry"]["type"] == "LineString")
    green = ((g > r + 60) & (g > b + 60)).sum()
    red = ((r > g + 100) & (r > b + 100)).sum()
    # measured: green 1.21x / 0.90x the rows' length in cells, red 16 pixels a tree on both worlds
    assert 0.7 * rows_m / truth.resolution_m <= green <= 1.5 * rows_m / truth.resolution_m
    assert 12 * summary["rows"]["trees"] <= red <= 20 * summary["rows"]["trees"]


# --- rows on a map built from a simulated bag ------------------------------------------------------
@pytest.fixture(scope="module")
def built_orchard(tmp_path_factory):
    """The 4-row, 30 m world mapped from its simulated bag (every 2nd scan, ground-truth poses so
    that the map is in the world frame), as `orchard-map` writes it: map.yaml and map_clean.yaml."""
    from datasets.sim import cached_run
    from slam.map_pipeline import MapPipelineConfig, build_map

    seed, world = WORLDS["4 rows"]
    run = cached_run("orchard-rows", None, seed, world=world)
    out = tmp_path_factory.mktemp("built-orchard")
    build_map(run / "bag", out, MapPipelineConfig(scan_stride=2), poses=run / "ground_truth.tum")
    return out, yaml.safe_load((run / "world.yaml").read_text())["world"]


def true_tree_spacing_m(world: dict) -> float:
    """Median gap between neighbouring trees of one row (the simulator jitters them)."""
    gaps = []
    for row in {t["row"] for t in world["trees"]}:
        x = np.sort([t["xy"][0] for t in world["trees"] if t["row"] == row])
        gaps.extend(np.diff(x))
    return float(np.median(gaps))


def test_the_rows_of_a_built_and_cleaned_map_match_the_simulated_world(built_orchard):
    out, world = built_orchard
    rows_y, spacing = np.sort(world["rows_y_m"]), true_tree_spacing_m(world)
    trees = np.array([t["xy"] for t in world["trees"]])
    for name in ("map.yaml", "map_clean.yaml"):
        model = detect_rows(load_map(out / name))
        assert len(model.rows) == len(rows_y), name
        assert abs(np.angle(np.exp(2j * model.heading_rad))) / 2 < np.radians(1.0), name
        for row, y in zip(model.rows, rows_y):  # listed bottom to top, each on its true line
            _, across = row.coordinates(np.array([[world["row_x_range_m"][0], y], [world["row_x_range_m"][1], y]]))
            assert np.abs(across).max() < 0.3, (name, y, across)
            assert row.spacing_m == pytest.approx(spacing, abs=0.2), name
        found = np.vstack([r.trees_xy for r in model.rows])
        matched = np.linalg.norm(trees[:, None] - found[None], axis=2).min(axis=1) < 0.5
        assert matched.mean() >= 0.8, (name, int(matched.sum()), len(trees))  # measured 42 and 40 of 48
    # the cleaned map's blobs scatter across the rows more than the fixed 0.4 m allowed
    assert detect_rows(load_map(out / "map_clean.yaml")).across_tolerance_m > 0.5


def test_orchard_plan_rows_covers_every_true_lane_of_the_built_map(built_orchard, tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    from test_row_coverage import true_lane_coverage

    out, world = built_orchard
    rows_y, x_range = world["rows_y_m"], world["row_x_range_m"]
    plan = tmp_path / "plan"
    res = subprocess.run([str(Path(sys.executable).parent / "orchard-plan"), "--map", str(out / "map_clean.yaml"),
                          "--rows", "--start", f"{x_range[0] - 2.0},{min(rows_y) - 2.5},0", "-o", str(plan), "--json"],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert summary["rows"] == len(rows_y) and summary["lanes"] == len(rows_y) + 1
    path = np.loadtxt(plan / "path.csv", delimiter=",", skiprows=1)
    coverage = true_lane_coverage(path[:, :2], rows_y, x_range)
    assert coverage.min() >= 0.9, coverage


def test_a_row_with_canopy_pieces_half_way_between_its_trees_is_found_at_the_blocks_spacing():
    """Four rows of 12 trees 2.5 m apart, 4 m between rows; in the second, a canopy piece 1.25 m
    past each tree. That row alone fits 1.25 m best and was dropped (3 rows found; on the built map
    of a 175 s waypoints run, seed 9, a row at 1.24 m left too few and the site was 'generic')."""
    res = 0.05
    data = np.zeros((400, 800), np.int8)  # 20 m x 40 m, free
    for row in range(4):
        r = int((4.0 + 4.0 * row) / res)
        for tree in range(12):
            c = int((5.0 + 2.5 * tree) / res)
            data[r - 3:r + 3, c - 3:c + 3] = 100  # a 0.3 m trunk
            if row == 1:
                piece = c + int(1.25 / res)
                data[r - 2:r + 2, piece - 2:piece + 2] = 100  # a 0.2 m canopy piece
    model = detect_rows(OccupancyGrid(data, res, (0.0, 0.0)))
    assert len(model.rows) == 4
    assert [r.spacing_m for r in model.rows] == pytest.approx([2.5] * 4, abs=0.01)
    assert [len(r.trees_xy) for r in model.rows] == [12] * 4


@pytest.mark.parametrize("seed", [0, 1])
def test_rows_of_trees_1_m_apart_are_all_found_at_their_spacing(seed):
    """29 rows 4 m apart of 31 trunks 0.5 m across, 1 m apart (0.1 m jitter): pieces merged at the
    1 m minimum spacing joined neighbouring trees, so 17 / 18 rows were found at about 1.9 m."""
    from navigation.experiments import framed
    from navigation.synthetic_maps import orchard_grid

    model = detect_rows(framed(orchard_grid(40, 120, tree_spacing_m=1.0, seed=seed)))
    assert len(model.rows) == 29
    offsets = [float(r.point_xy @ np.array([-r.direction_xy[1], r.direction_xy[0]])) for r in model.rows]
    np.testing.assert_allclose(np.abs(offsets), 4.0 * np.arange(1, 30), atol=0.1)
    assert [r.spacing_m for r in model.rows] == pytest.approx([1.0] * 29, abs=0.05)
    assert sum(len(r.trees_xy) for r in model.rows) >= 0.97 * 29 * 31


@pytest.mark.parametrize("tree_spacing_m", [1.5, 2.5])
def test_a_block_of_many_short_rows_is_read_along_its_rows_not_its_columns(tree_spacing_m):
    """29 rows of 30 m, 4 m apart: each column across them holds 29 trees, a row 13-21, so the
    Hough peak took the columns: 13 / 21 'rows' 1.5-2.5 m apart with trees 4 m apart. Rows are the
    lines whose trees stand closer than the lines do."""
    from navigation.experiments import framed
    from navigation.synthetic_maps import orchard_grid

    model = detect_rows(framed(orchard_grid(40, 120, tree_spacing_m=tree_spacing_m)))
    assert len(model.rows) == 29
    assert abs(np.angle(np.exp(2j * model.heading_rad))) / 2 < np.radians(1.0)  # along x
    assert [r.spacing_m for r in model.rows] == pytest.approx([tree_spacing_m] * 29, abs=0.05)
