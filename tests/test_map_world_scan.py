"""The map world's planar laser: one compiled march per beam gives the ranges of the numpy form that
stepped all beams together, to the bit."""

import numpy as np

from datasets.records import OccupancyGrid
from navigation.map_world import MapWorld, _march


def _march_all_beams_at_once(world: MapWorld, pose: np.ndarray, unit: np.ndarray):
    """The former numpy form: every active beam advanced one sphere-tracing step per pass."""
    res = world.grid.resolution_m
    ranges = np.full(len(unit), 0.5 * res)
    hit = np.zeros(len(unit), dtype=bool)
    active = np.arange(len(unit))
    while active.size:
        rc = world.grid.world_to_grid(pose[:2] + ranges[active, None] * unit[active])
        inside = world.grid.inside(rc)
        rc = np.clip(rc, 0, np.array(world.occupied.shape) - 1)
        occupied = world.occupied[rc[:, 0], rc[:, 1]] & inside
        hit[active[occupied]] = True
        step = np.maximum(world._distance[rc[:, 0], rc[:, 1]] - 1.415 * res, 0.5 * res)
        ranges[active] += np.where(occupied, 0.0, step)
        active = active[~occupied & inside & (ranges[active] <= world.max_range_m)]
    return ranges, hit


def _world(rows: int = 240, cols: int = 400, obstacles: bool = True) -> MapWorld:
    data = np.zeros((rows, cols), np.int8)  # 20 m x 12 m at 5 cm, origin off the cell lattice
    if obstacles:
        data[0, :100] = data[:, 0] = data[-1, 150:] = 100  # walls with gaps: some beams leave the map
        data[100:112, 200:207] = 100
        data[30, 30:330:7] = 100  # a row of single cells (trunks)
    world = MapWorld(OccupancyGrid(data, 0.05, (-3.013, -2.507)), max_range_m=12.0, seed=4)
    world.add_circle((9.0, 6.5), 0.4)
    return world


def _unit(yaw: float, beams: int) -> np.ndarray:
    angles = -np.pi + 2 * np.pi / beams * np.arange(beams)
    return np.column_stack([np.cos(yaw + angles), np.sin(yaw + angles)])


def test_each_beam_marched_alone_stops_where_the_beams_stepped_together_did_to_the_bit():
    rng = np.random.default_rng(7)
    world = _world()
    poses = [np.array([rng.uniform(-3.5, 17.5), rng.uniform(-3.0, 9.5), rng.uniform(-np.pi, np.pi)]) for _ in range(60)]
    poses += [np.array([-50.0, 3.0, 0.3]), np.array([7.0, 3.0, 0.0])]  # off the map; inside the box
    hits = 0
    for pose in poses:
        unit = _unit(pose[2], 360)
        res = world.grid.resolution_m
        ranges, hit = _march(pose[:2], unit, world.occupied, world._distance, *world.grid.origin_xy, res,
                             np.float32(1.415 * res), np.float32(0.5 * res), world.max_range_m)
        want_ranges, want_hit = _march_all_beams_at_once(world, pose, unit)
        np.testing.assert_array_equal(hit, want_hit)
        np.testing.assert_array_equal(ranges, want_ranges)
        hits += int(hit.sum())
    assert 5000 < hits < 60 * 360  # most beams end on an obstacle, some leave the map or the range


def test_a_scan_in_an_empty_world_returns_nothing_and_one_beside_a_wall_its_distance():
    empty = _world(obstacles=False)
    empty.remove(1)
    assert np.isinf(empty.scan(np.array([5.0, 3.0, 0.0])).ranges_m).all()
    world = _world()
    scan = world.scan(np.array([6.0, 2.8, 0.0]))  # the box's near face (col 200) 0.987 m ahead
    ahead = scan.ranges_m[180]  # beam 180 of 360 points along the heading
    assert abs(ahead - 0.987) < 0.05 + 3 * world.range_noise_m
