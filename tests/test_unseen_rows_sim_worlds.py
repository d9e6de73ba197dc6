"""Tree rows of the simulator's ground-truth map of a block of 6 rows of 60 m (seed 1: 132 trees,
8 % of positions empty). Many of its trunks are thin: blobs below the tree-sized area that rows
are found from, so a row's regular run of tree-sized blobs stops at gaps of 4-8 positions."""

import numpy as np
import pytest

from mapping.rows import detect_rows


@pytest.fixture(scope="module")
def six_rows():
    from datasets.sim.config import GtMapConfig, WorldConfig
    from datasets.sim.gt_map import ground_truth_map
    from datasets.sim.world import World

    world = World(WorldConfig(rows=6, row_length_m=60.0), seed=1)
    return ground_truth_map(world, GtMapConfig()), world


def test_every_row_of_the_six_row_block_is_found_on_its_line_and_spacing(six_rows):
    """Before: 4 of 6 rows passed (rows 2 and 3 had regular runs of 8 and 7 tree-sized blobs, under
    half of the positions they span once grown by the thin trunks that fill their gaps), and the 4
    held 46 % of the block's tree-sized blobs, under min_on_row_share: no rows at all."""
    grid, world = six_rows
    model = detect_rows(grid)
    assert len(model.rows) == 6
    offsets = [float(r.point_xy @ np.array([-r.direction_xy[1], r.direction_xy[0]])) for r in model.rows]
    np.testing.assert_allclose(offsets, 4.0 * np.arange(6), atol=0.2)
    assert [r.spacing_m for r in model.rows] == pytest.approx([2.5] * 6, abs=0.05)
    assert abs(np.angle(np.exp(2j * model.heading_rad))) / 2 < np.radians(1.0)
    # measured 98 of the 132 trees (a row's lattice walk stops where a canopy piece shifts it)
    trees = np.array([t["xy"] for t in world.trees])
    found = np.vstack([r.trees_xy for r in model.rows])
    nearest = np.linalg.norm(found[:, None] - trees[None], axis=2).min(axis=1)
    assert len(found) >= 90
    assert np.median(nearest) < 0.3


def test_the_rows_of_a_block_of_trees_1_25_m_apart_are_found():
    """4 rows of 30 m, trees 1.25 m apart (seed 0): their canopies join 2-5 trees into one blob,
    so a row's regular run of tree-sized blobs is short and the thin trunks fill its gaps. Before:
    no rows; now all 4 at 1.17-1.34 m (the fourth only over its first 10 m)."""
    from datasets.sim.config import GtMapConfig, WorldConfig
    from datasets.sim.gt_map import ground_truth_map
    from datasets.sim.world import World

    grid = ground_truth_map(World(WorldConfig(rows=4, row_length_m=30.0, tree_spacing_m=1.25), seed=0), GtMapConfig())
    model = detect_rows(grid)
    assert len(model.rows) == 4
    offsets = [float(r.point_xy @ np.array([-r.direction_xy[1], r.direction_xy[0]])) for r in model.rows]
    np.testing.assert_allclose(offsets, 4.0 * np.arange(4), atol=0.2)
    assert [r.spacing_m for r in model.rows] == pytest.approx([1.25] * 4, abs=0.1)
