"""The obstacle layer's ray clearing: one compiled pass per ray unmarks the cells the former numpy
form did, (N, S, 2) samples at once, to the cell."""

import numpy as np

from datasets.records import OccupancyGrid
from navigation.config import CostmapConfig
from navigation.obstacle_layer import ObstacleLayer, _clear_rays


def _cleared_as_before(layer: ObstacleLayer, sensor_xy: np.ndarray, offsets: np.ndarray, ranges: np.ndarray) -> None:
    """The former numpy form of ObstacleLayer._clear."""
    res = layer.resolution_m
    reach = np.minimum(ranges, layer.config.raytrace_range_m) - res
    n_steps = int(np.ceil(max(reach.max(), 0.0) / (0.5 * res))) + 1
    if n_steps <= 1:
        return
    dist = np.arange(n_steps) * (0.5 * res)
    unit = offsets / np.maximum(ranges, 1e-9)[:, None]
    samples = sensor_xy + unit[:, None, :] * dist[None, :, None]
    keep = dist[None, :] <= reach[:, None]
    rc, ok = layer._cells(samples[keep])
    layer.marks[rc[ok, 0], rc[ok, 1]] = False


def test_each_ray_cleared_alone_unmarks_the_cells_all_rays_sampled_together_did():
    rng = np.random.default_rng(3)
    config = CostmapConfig()
    compiled = ObstacleLayer((160, 220), 0.05, (-2.013, -1.487), config)  # 11 m x 8 m, off the cell lattice
    before = ObstacleLayer((160, 220), 0.05, (-2.013, -1.487), config)
    cleared = 0
    for _ in range(40):
        marks = rng.random((160, 220)) < 0.5
        compiled.marks[:], before.marks[:] = marks, marks
        sensor = rng.uniform([-3.0, -2.0], [10.0, 7.0])  # at times off the map
        angles = rng.uniform(-np.pi, np.pi, 300)
        ranges = rng.uniform(0.02, 6.0, 300)  # some shorter than a cell, some past raytrace_range_m
        offsets = ranges[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])
        compiled._clear(sensor, offsets, np.hypot(offsets[:, 0], offsets[:, 1]))
        _cleared_as_before(before, sensor, offsets, np.hypot(offsets[:, 0], offsets[:, 1]))
        np.testing.assert_array_equal(compiled.marks, before.marks)
        cleared += int((marks & ~compiled.marks).sum())
    assert cleared > 10000


def test_a_ray_clears_the_cells_from_the_sensor_to_its_reach_and_no_further():
    layer = ObstacleLayer((100, 100), 0.05, (0.0, 0.0), CostmapConfig())
    layer.marks[50, :] = True
    _clear_rays(layer.marks, 1.0, 2.525, np.array([[1.0, 0.0]]), np.array([1.94]),
                np.arange(100) * 0.025, 0.0, 0.0, 0.05)
    assert not layer.marks[50, 20:59].any() and layer.marks[50, 59:].all() and layer.marks[50, :20].all()
