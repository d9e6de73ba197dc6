"""The lane rule on the simulator's ground-truth maps of worlds whose rows are found short or not
at all: every occupied cell of such a map is real structure, so the lanes pass must erase none.

Trees 1.5 m apart with the default canopies (8 rows of 20 m, 3 m apart, seed 4): canopies join
two to four trees into blobs too large for trees, and rows 1 and 3 are found only up to x = 11 m
of their 19.5 m. Trees 1 m apart in rows 1.5 m apart (6 rows of 30 m, seed 2): the row at y 3 m
is not found. The posts 1 m beyond each row's ends and the
thin trunks past where a row was found lie on the row's line: the lane rule took them for noise.
"""

import numpy as np
import pytest

from mapping.cleanup import clean_map
from mapping.config import CleanupConfig


def truth_map(seed: int, **world):
    from datasets.sim.config import GtMapConfig, WorldConfig
    from datasets.sim.gt_map import ground_truth_map
    from datasets.sim.world import World

    return ground_truth_map(World(WorldConfig(**world), seed=seed), GtMapConfig())


def erased_xy(truth, cleaned) -> np.ndarray:
    """(N, 2) the cells occupied in `truth` that are not in `cleaned`."""
    return truth.grid_to_world(np.argwhere((truth.data >= 65) & (cleaned.data < 65)))


@pytest.fixture(scope="module")
def joined_canopies():
    truth = truth_map(4, rows=8, row_spacing_m=3.0, tree_spacing_m=1.5, row_length_m=20.0)
    return truth, *clean_map(truth, CleanupConfig(boundary="none", leak_width_m=0.0))


def test_the_posts_and_trunks_beyond_where_a_row_was_found_stay(joined_canopies):
    """Before: 22 cells erased by the lanes pass, the posts at (21, 3), (21, 9), (-1, 15),
    (21, 15) and the trunk of row 3's tree at x 16.38 m (radius 0.06 m)."""
    truth, cleaned, report = joined_canopies
    assert report["rows"]["rows"] == 8
    ends_x = sorted(round(float(r.end_xy[0])) for r in report["row_model"].rows)
    assert ends_x[:2] == [11, 11]  # rows 1 and 3 found short: the case this test is about
    assert report["passes"]["lanes"] == 0
    assert len(erased_xy(truth, cleaned)) == 0


def test_the_trunks_of_a_row_not_found_between_two_found_rows_stay():
    """Rows found at y 0, 1.5, 4.5, 6 and 7.5 m (from the thin trunks: the canopies alone gave
    1.5, 2.9, 6 and 7.5): the line at 3 m is a row missing between two found rows 2 row distances
    apart. Before the missing-row rule 38 cells of such a row were erased by the lanes pass (its
    posts and thin trunks); before the rows came from the trunks 50 real cells went, 30 of them by
    the lanes pass on the row at 0 m; now the lanes pass erases none and only 2-cell trunks go, as
    speckle (at most 2 cells) anywhere."""
    truth = truth_map(2, rows=6, row_spacing_m=1.5, tree_spacing_m=1.0, canopy_radius_across_m=(0.3, 0.45),
                      canopy_radius_along_m=(0.4, 0.6), trunk_radius_m=(0.04, 0.08))
    cleaned, report = clean_map(truth, CleanupConfig(boundary="none", leak_width_m=0.0))
    offsets = sorted(float(r.point_xy[1]) for r in report["row_model"].rows)
    assert len(offsets) == 5 and np.abs(np.array(offsets) - [0.0, 1.5, 4.5, 6.0, 7.5]).max() < 0.15
    erased = erased_xy(truth, cleaned)
    assert report["passes"]["lanes"] == 0
    assert len(erased) == report["passes"]["speckle"] == 20
    assert not (np.abs(erased[:, 1] - 3.0) < 0.5).any()
