"""The cleanup keeps the rows of the map as built where the sensor saw trees far beyond the free
space the robot's trajectory reaches: the boundary pass (reachable) cut every row back to that
free space, and after the leaks pass narrowed it, a row's far trees (or the whole row) were gone.

1. A drawn block (4 rows of 12 trees, 2.5 m apart along, 4 m across) whose free space ends at
   x = 12 m, its trees beyond standing in unknown space, at 5 cm (the cleanup's own grid) and at
   2.5 cm (the working grid);
2. the simulated orchard of a new user's trial (128 beams at 5 Hz, seed 8, 15 s, mapped by
   `orchard-map` with its odometry): 4 rows on the map as built; before, the cleaned map kept
   4 rows of 7, 9, 9 and 6 of their 12, 12, 13 and 12 positions (44 -> 28 trees)."""

import numpy as np
import pytest

from datasets.records import OccupancyGrid
from mapping.cleanup import clean_map
from mapping.rows import detect_rows

ROWS_Y_M, TREES_X_M = 4.0 * np.arange(4), 2.0 + 2.5 * np.arange(12)


def drawn_block(resolution_m: float, tree_half_m: float = 0.1, canopy_pieces: bool = False) -> OccupancyGrid:
    """Unknown beyond x = 12 m, free before it (the robot drove along y = 6 m), trees 2 tree_half_m
    across; canopy_pieces: a 0.1 m piece 0.4-0.6 m to the side of every tree."""
    origin = np.array([-2.0, -3.0])
    h, w = int(round(18.0 / resolution_m)), int(round(34.0 / resolution_m))
    data = np.full((h, w), OccupancyGrid.UNKNOWN, np.int8)
    x = origin[0] + (np.arange(w) + 0.5) * resolution_m
    data[:, x < 12.0] = OccupancyGrid.FREE
    yy, xx = np.meshgrid(origin[1] + (np.arange(h) + 0.5) * resolution_m, x, indexing="ij")
    for y in ROWS_Y_M:
        for tx in TREES_X_M:
            data[(np.abs(xx - tx) <= tree_half_m) & (np.abs(yy - y) <= tree_half_m)] = OccupancyGrid.OCCUPIED
            if canopy_pieces:
                data[(np.abs(xx - tx) <= 0.05) & (yy - y >= 0.4) & (yy - y <= 0.6)] = OccupancyGrid.OCCUPIED
    return OccupancyGrid(data, resolution_m, origin, "map")


def row_table(model):
    """(rows, 4): offset across, spacing, first and last tree along (metres)."""
    out = []
    for r in model.rows:
        normal = np.array([-r.direction_xy[1], r.direction_xy[0]])
        along = r.trees_xy @ r.direction_xy
        out.append([float(r.point_xy @ normal), r.spacing_m, along.min(), along.max()])
    return np.array(out)


@pytest.mark.parametrize("resolution_m", [0.05, 0.025])
def test_drawn_rows_beyond_the_free_space_keep_all_their_trees(resolution_m):
    grid = drawn_block(resolution_m)
    trajectory = np.column_stack([np.linspace(0.0, 10.0, 50), np.full(50, 6.0)])
    built = detect_rows(grid)
    cleaned, report = clean_map(grid, trajectory_xy=trajectory)
    kept = detect_rows(cleaned)
    assert len(built.rows) == 4 and len(kept.rows) == 4, report["rows"]
    table = row_table(kept)
    np.testing.assert_allclose(table[:, 0], ROWS_Y_M, atol=0.05)
    np.testing.assert_allclose(table[:, 1], 2.5, atol=0.02)
    np.testing.assert_allclose(table[:, 2:], np.tile([TREES_X_M[0], TREES_X_M[-1]], (4, 1)), atol=0.05)
    assert [len(r.trees_xy) for r in kept.rows] == [12] * 4
    occupied = cleaned.data == OccupancyGrid.OCCUPIED
    assert occupied.sum() == (grid.data == OccupancyGrid.OCCUPIED).sum()


@pytest.fixture(scope="module")
def trial_maps(tmp_path_factory):
    from datasets.map_io import load_map
    from datasets.sim import cached_run
    from slam.map_pipeline import MapPipelineConfig, build_map

    lidar = {"azimuth_step_deg": 0.35, "elevations_deg": np.linspace(-22.5, 22.5, 128).tolist(), "layout": "ouster",
             "rate_hz": 5.0}
    run = cached_run("orchard-rows", 15.0, 8, lidar=lidar)
    out = tmp_path_factory.mktemp("orchard-map")
    build_map(run / "bag", out, MapPipelineConfig())
    return load_map(out / "map.yaml"), load_map(out / "map_clean.yaml")


def test_the_cleaned_trial_map_keeps_the_rows_of_the_map_as_built(trial_maps):
    built_grid, clean_grid = trial_maps
    built, kept = detect_rows(built_grid), detect_rows(clean_grid)
    assert len(built.rows) == 4  # the world's 4 rows, 4 m apart, trees 2.5 m apart
    before = row_table(built)
    np.testing.assert_allclose(np.diff(before[:, 0]), 4.0, atol=0.3)
    np.testing.assert_allclose(before[:, 1], 2.5, atol=0.15)
    assert len(kept.rows) == 4, kept.summary()
    after = row_table(kept)
    np.testing.assert_allclose(after[:, 0], before[:, 0], atol=0.15)
    np.testing.assert_allclose(after[:, 1], before[:, 1], atol=0.05)
    np.testing.assert_allclose(after[:, 2:], before[:, 2:], atol=0.5 * 2.5)  # the same first and last trees
    assert sum(len(r.trees_xy) for r in kept.rows) >= sum(len(r.trees_xy) for r in built.rows)
