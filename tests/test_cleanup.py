"""Map cleanup on a synthetic orchard map with injected speckle, pinholes and leaks."""

import json

import numpy as np
import pytest

from datasets.records import OccupancyGrid
from mapping.cleanup import clean_map, close_gaps, remove_speckle, trinary
from mapping.config import CleanupConfig
from mapping.errors import MappingError
from mapping.polygons import load_zones

RES = 0.05


def orchard_truth() -> tuple[np.ndarray, np.ndarray]:
    """A 24 m x 14 m walled block (unknown beyond) with 4 rows of trunks 0.1..0.3 m across.
    -> (H, W) trinary data, (N, 2) trajectory xy along the lanes."""
    h, w = 320, 520
    data = np.full((h, w), -1, dtype=np.int8)
    data[20:300, 20:500] = 0
    data[20:22, 20:500] = data[298:300, 20:500] = 100
    data[20:300, 20:22] = data[20:300, 498:500] = 100
    yy, xx = np.mgrid[:h, :w]
    centres = (np.stack([yy, xx], -1) + 0.5) * RES
    rng = np.random.default_rng(3)
    for row_y in (3.5, 6.5, 9.5, 12.5):
        for x in np.arange(3.0, 23.0, 2.0):
            radius = rng.uniform(0.05, 0.15)
            inside = np.hypot(centres[..., 1] - x, centres[..., 0] - row_y) <= radius
            data[inside] = 100
    lanes = np.concatenate([np.column_stack([np.linspace(2, 23, 200), np.full(200, y)]) for y in (2.0, 5.0, 8.0, 11.0)])
    return data, lanes


def inject_noise(truth: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Speckle (1-2 occupied cells) and pinholes (unknown) in free space, a gap in the north wall
    with free space leaking beyond it. -> noisy data, (H, W) bool noise cells."""
    rng = np.random.default_rng(seed)
    noisy = truth.copy()
    free_rc = np.argwhere(truth == 0)
    # keep injected noise away from structure so that it is unambiguous
    from scipy import ndimage

    near_structure = ndimage.binary_dilation(truth == 100, iterations=4)
    free_rc = free_rc[~near_structure[free_rc[:, 0], free_rc[:, 1]]]
    picks = free_rc[rng.choice(len(free_rc), 400, replace=False)]
    noisy[picks[:200, 0], picks[:200, 1]] = 100
    pairs = picks[200:300]
    noisy[pairs[:, 0], pairs[:, 1]] = 100
    noisy[pairs[:, 0], np.minimum(pairs[:, 1] + 1, truth.shape[1] - 1)] = 100
    holes = picks[300:]
    noisy[holes[:, 0], holes[:, 1]] = -1
    noisy[298:300, 250:252] = 0  # a two-cell gap in the north wall ...
    yy, xx = np.mgrid[300:320, 200:302]
    fan = np.abs(xx - 251) <= (yy - 299) * 2.5
    noisy[300:320, 200:302][fan] = 0  # ... and the fan of free space the rays painted beyond it
    # clipped but realistic: the gap and leak cells are noise too
    noise = noisy != truth
    return noisy, noise


def test_cleanup_removes_95_percent_of_injected_noise_and_changes_at_most_1_percent_of_obstacles():
    truth, lanes = orchard_truth()
    noisy, noise = inject_noise(truth)
    grid = OccupancyGrid(noisy, RES)
    cleaned, report = clean_map(grid, CleanupConfig(), trajectory_xy=lanes)
    removed = (cleaned.data == truth) & noise
    noise_removed = removed.sum() / noise.sum()
    obstacle = truth == 100
    obstacle_changed = (cleaned.data[obstacle] != 100).sum() + ((cleaned.data == 100) & ~obstacle & ~noise).sum()
    assert noise.sum() > 1500
    assert noise_removed >= 0.95, f"noise removed {noise_removed:.3f}"
    assert obstacle_changed / obstacle.sum() <= 0.01, f"obstacle cells changed {obstacle_changed / obstacle.sum():.4f}"
    assert report["passes"]["speckle"] >= 400 - 5
    # the leak is the fan painted beyond the wall's gap, every cell of it unknown again; the gap closed
    yy, xx = np.mgrid[300:320, 200:302]
    fan = np.abs(xx - 251) <= (yy - 299) * 2.5
    assert report["passes"]["leaks"] == fan.sum() and (cleaned.data[300:320, 200:302][fan] == -1).all()
    assert report["passes"]["gaps"] >= 4 and (cleaned.data[298:300, 250:252] == 100).all()


def test_cleaning_a_cleaned_map_changes_nothing():
    truth, lanes = orchard_truth()
    noisy, _ = inject_noise(truth, seed=5)
    for config in (CleanupConfig(), CleanupConfig(outside="occupied"), CleanupConfig(boundary="explored")):
        once, _ = clean_map(OccupancyGrid(noisy, RES), config, trajectory_xy=lanes)
        twice, report = clean_map(once, config, trajectory_xy=lanes)
        np.testing.assert_array_equal(twice.data, once.data)
        assert sum(report["passes"].values()) == 0 and report["rounds"] == 1


def test_cleanup_keeps_the_geometry_of_its_input():
    truth, lanes = orchard_truth()
    grid = OccupancyGrid(truth, RES, (-3.25, 7.5), frame="odom")
    cleaned, _ = clean_map(grid, CleanupConfig(), trajectory_xy=lanes + (-3.25, 7.5))
    assert cleaned.shape == grid.shape and cleaned.resolution_m == RES
    assert cleaned.origin_xy == (-3.25, 7.5) and cleaned.frame == "odom"


def test_a_thin_trunk_survives_every_pass():
    data = np.full((60, 60), 0, dtype=np.int8)
    data[30:32, 30:32] = 100  # 0.1 m x 0.1 m at 0.05 m
    cleaned, _ = clean_map(OccupancyGrid(data, RES), CleanupConfig(outside="occupied"))
    assert (cleaned.data[30:32, 30:32] == 100).all()
    assert (cleaned.data == 100).sum() == 4


def test_speckle_next_to_unknown_becomes_unknown_and_elsewhere_free():
    t = np.zeros((10, 10), dtype=np.int8)
    t[:, :3] = -1
    t[5, 3] = 100
    t[5, 7] = 100
    out = remove_speckle(t, 2)
    assert out[5, 3] == -1 and out[5, 7] == 0


def test_gap_closing_fills_a_three_cell_gap_but_not_a_five_cell_one():
    t = np.zeros((20, 40), dtype=np.int8)
    t[10, 0:10] = t[10, 13:20] = 100  # 3-cell gap
    t[10, 25:30] = t[10, 35:40] = 100  # 5-cell gap
    out = close_gaps(t, 3)
    assert (out[10, 10:13] == 100).all()
    assert (out[10, 30:35] == 0).all()


def test_trinary_uses_the_saver_thresholds():
    np.testing.assert_array_equal(trinary(np.array([[0, 20, 21, 64, 65, 100, -1]])), [[0, 0, -1, -1, 100, 100, -1]])


def test_keep_out_and_keep_in_polygons_from_yaml_and_geojson_paint_occupied(tmp_path):
    data = np.zeros((40, 40), dtype=np.int8)
    grid = OccupancyGrid(data, 0.1)
    (tmp_path / "zones.yaml").write_text("keep_out:\n  - [[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]]\n")
    cleaned, report = clean_map(grid, CleanupConfig(boundary="none"), zones=load_zones(tmp_path / "zones.yaml"))
    assert cleaned.data[15, 15] == 100 and cleaned.data[5, 5] == 0 and cleaned.data[25, 25] == 0
    assert 100 <= report["passes"]["zones"] <= 121
    geo = {"type": "FeatureCollection", "features": [{"type": "Feature", "properties": {"zone": "keep_in"},
           "geometry": {"type": "Polygon", "coordinates": [[[0.5, 0.5], [3.5, 0.5], [3.5, 3.5], [0.5, 3.5]]]}}]}
    (tmp_path / "zones.geojson").write_text(json.dumps(geo))
    cleaned, _ = clean_map(grid, CleanupConfig(boundary="none"), zones=load_zones(tmp_path / "zones.geojson"))
    assert cleaned.data[0, 0] == 100 and cleaned.data[39, 39] == 100 and cleaned.data[20, 20] == 0


def test_bad_polygon_files_are_named(tmp_path):
    with pytest.raises(MappingError, match=r"^polygon file not found: .*none\.yaml$"):
        load_zones(tmp_path / "none.yaml")
    (tmp_path / "bad.yaml").write_text("keep_out:\n  - [[1.0, 1.0], [2.0, 1.0]]\n")
    with pytest.raises(MappingError, match=r"keep_out\[0\]: a polygon needs at least 3 finite \[x, y\] points$"):
        load_zones(tmp_path / "bad.yaml")
    (tmp_path / "odd.yaml").write_text("keep_away: []\n")
    with pytest.raises(MappingError, match=r"unknown key 'keep_away' \(known: keep_out, keep_in\)$"):
        load_zones(tmp_path / "odd.yaml")
    (tmp_path / "line.geojson").write_text(json.dumps({"type": "Feature", "geometry": {"type": "LineString"}}))
    with pytest.raises(MappingError, match=r"feature 0: geometry must be a Polygon or MultiPolygon, got 'LineString'$"):
        load_zones(tmp_path / "line.geojson")


def test_weak_cells_sit_out_gap_closing_and_come_back_where_the_map_stays_free():
    data = np.zeros((80, 80), dtype=np.int8)
    data[0, :] = data[-1, :] = data[:, 0] = data[:, -1] = 100
    weak = np.zeros(data.shape, bool)
    weak[20:50:3, 20:50:3] = True  # a scatter 3 cells apart: the gap pass would fill it in
    data[weak] = 100
    config = CleanupConfig(boundary="none", speckle_max_cells=0)
    filled, _ = clean_map(OccupancyGrid(data, RES), config)
    assert (filled.data[20:48, 20:48] == 100).mean() > 0.9
    cleaned, report = clean_map(OccupancyGrid(data, RES), config, weak=weak)
    inner = (slice(10, 70), slice(10, 70))  # the wall corners round off, as without weak cells
    np.testing.assert_array_equal(cleaned.data[inner] == 100, data[inner] == 100)
    assert report["passes"]["weak_restored"] == weak.sum()
