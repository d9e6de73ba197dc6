"""Tree rows 1-1.5 m apart on the simulator's ground-truth maps: the canopies of neighbouring
trees merge and their blobs' centres scatter across the lanes, while the thin trunks stand on the
rows' lines. From the canopies alone: 6 rows 1.5 m apart gave 4 rows (1.5, 2.9, 6.0, 7.5 m), 8 rows
1 m apart 7 rows 9.3 deg off their direction at 1.15-1.38 m offsets, 5 rows 1.25 m apart 4 rows
(1.20-4.95 m)."""

import math

import numpy as np
import pytest

from mapping.rows import detect_rows


def truth_model(seed: int, **world):
    from datasets.sim.config import GtMapConfig, WorldConfig
    from datasets.sim.gt_map import ground_truth_map
    from datasets.sim.world import World

    return detect_rows(ground_truth_map(World(WorldConfig(**world), seed=seed), GtMapConfig()))


def offsets_and_heading(model):
    u = model.rows[0].direction_xy
    offsets = np.array([float(r.point_xy @ np.array([-u[1], u[0]])) for r in model.rows])
    heading_deg = math.degrees(abs(np.angle(np.exp(2j * model.heading_rad))) / 2)
    return np.sort(offsets), heading_deg


def test_eight_rows_1_m_apart_are_all_found_along_their_direction():
    model = truth_model(3, rows=8, row_spacing_m=1.0, tree_spacing_m=1.0, canopy_radius_across_m=(0.2, 0.3),
                        canopy_radius_along_m=(0.3, 0.5), trunk_radius_m=(0.04, 0.06), row_length_m=20.0)
    offsets, heading_deg = offsets_and_heading(model)
    np.testing.assert_allclose(offsets, np.arange(8.0), atol=0.1)
    assert heading_deg < 0.5
    assert [r.spacing_m for r in model.rows] == pytest.approx([1.0] * 8, abs=0.16)


def test_five_of_six_rows_1_5_m_apart_are_found_on_their_lines():
    model = truth_model(2, rows=6, row_spacing_m=1.5, tree_spacing_m=1.0, canopy_radius_across_m=(0.3, 0.45),
                        canopy_radius_along_m=(0.4, 0.6), trunk_radius_m=(0.04, 0.08))
    offsets, heading_deg = offsets_and_heading(model)
    np.testing.assert_allclose(offsets, [0.0, 1.5, 4.5, 6.0, 7.5], atol=0.1)  # 3.0 m: not found
    assert heading_deg < 0.5
    assert [r.spacing_m for r in model.rows] == pytest.approx([1.0] * 5, abs=0.05)


def test_five_rows_1_25_m_apart_are_all_found():
    model = truth_model(7, rows=5, row_spacing_m=1.25, tree_spacing_m=1.25, canopy_radius_across_m=(0.25, 0.4),
                        canopy_radius_along_m=(0.4, 0.6))
    offsets, heading_deg = offsets_and_heading(model)
    np.testing.assert_allclose(offsets, 1.25 * np.arange(5), atol=0.1)
    assert heading_deg < 0.5
    assert [r.spacing_m for r in model.rows] == pytest.approx([1.25] * 5, abs=0.2)
