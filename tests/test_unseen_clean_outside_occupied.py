"""orchard-clean-map with `outside: occupied` keeps the rows of the map as built: a drawn block
(4 rows of 12 trees 0.6 m across, 2.5 m apart along, 4 m across; a canopy piece 0.4-0.6 m off
each tree's line) whose free space ends at x = 12 m. The trees beyond stay (the boundary keeps
the rows' trees with a 0.15 m margin), but the pieces beside them, off the row line, kept their
value inside that margin and touched the occupied outside, joining each far tree to it. Before:
the cleaned map's rows held 5 of their 12 trees each (outside: unknown 12); on the 128-beam trial
map (orchard-sim seed 8, 15 s) 35 trees against 46 with outside: unknown; now 12 and 47. At
2.5 cm (cleaned on a 5 cm working grid, whose boundary works per working cell) they were kept
before too."""

import numpy as np
import pytest

from datasets.records import OccupancyGrid
from mapping.cleanup import clean_map
from mapping.config import CleanupConfig
from mapping.rows import detect_rows
from test_unseen_rows_beyond_free_space import ROWS_Y_M, drawn_block


def block_with_canopy_pieces(resolution_m: float = 0.05) -> OccupancyGrid:
    return drawn_block(resolution_m, tree_half_m=0.3, canopy_pieces=True)


@pytest.mark.parametrize("resolution_m", [0.05, 0.025])  # the cleanup's own grid, and its working grid
def test_the_rows_beyond_the_free_space_keep_their_trees_with_an_occupied_outside(resolution_m):
    grid = block_with_canopy_pieces(resolution_m)
    trajectory = np.column_stack([np.linspace(0.0, 10.0, 50), np.full(50, 6.0)])
    cleaned, _ = clean_map(grid, CleanupConfig(outside="occupied"), trajectory_xy=trajectory)
    model = detect_rows(cleaned)
    assert [len(r.trees_xy) for r in model.rows] == [12] * 4
    offsets = [float(r.point_xy @ np.array([-r.direction_xy[1], r.direction_xy[0]])) for r in model.rows]
    np.testing.assert_allclose(np.abs(offsets), ROWS_Y_M, atol=0.1)
    far = cleaned.world_to_grid(np.array([[30.0, 2.0], [20.0, 6.0]]))  # lanes beyond the free space
    assert (cleaned.data[far[:, 0], far[:, 1]] == OccupancyGrid.OCCUPIED).all()
