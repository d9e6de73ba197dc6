"""Map quality figures: occupied F1 within a radius, free accuracy, trunk recall, frames."""

import math

import numpy as np

from datasets.records import OccupancyGrid
from datasets.transforms import se2
from mapping.quality import compare_maps, trunk_recall


def reference() -> OccupancyGrid:
    data = np.zeros((40, 60), dtype=np.int8)
    data[10, 5:55] = 100
    data[30:32, 20:22] = 100
    return OccupancyGrid(data, 0.05, (0.0, 0.0), "map")


def test_a_map_matches_itself_perfectly():
    q = compare_maps(reference(), reference())
    assert q["precision"] == q["recall"] == q["f1"] == 1.0
    assert q["free_accuracy"] == 1.0 and q["known_share"] == 1.0


def test_a_one_cell_shift_matches_within_ten_centimetres_but_not_within_zero():
    shifted = OccupancyGrid(reference().data, 0.05, (0.0, 0.05))
    assert compare_maps(shifted, reference(), 0.10)["f1"] == 1.0
    assert compare_maps(shifted, reference(), 0.0)["f1"] < 0.2


def test_half_the_obstacles_missing_halves_the_recall_and_keeps_the_precision():
    est = reference().data.copy()
    est[10, 30:55] = 0
    est[30:32, 20:22] = 0
    q = compare_maps(OccupancyGrid(est, 0.05), reference(), 0.0)
    assert q["precision"] == 1.0
    assert q["recall"] == 25 / 54


def test_an_estimate_in_a_rotated_frame_is_compared_through_its_transform():
    ref = reference()
    # the same map expressed in a frame turned by 90 degrees and moved: rows become columns
    T_ref_est = se2(3.0, 0.0, math.pi / 2)
    est = OccupancyGrid(np.ascontiguousarray(np.rot90(ref.data, k=1)), 0.05, (0.0, 0.0))
    # est cell (r, c) centre maps into the reference frame at x = 3 - y_est, y = x_est
    q = compare_maps(est, ref, 0.0, T_ref_est=T_ref_est)
    assert q["f1"] == 1.0
    assert compare_maps(est, ref, 0.0)["f1"] < 0.2


def test_trunk_recall_counts_trunks_with_an_occupied_cell_within_radius_plus_margin():
    grid = reference()
    trunks = np.array([[1.05, 1.55], [2.0, 2.0], [2.0, 0.55]])
    found = trunk_recall(grid, trunks, [0.05, 0.05, 0.05], 0.10)
    assert found == {"trunks": 3, "found": 2, "recall": 2 / 3}
