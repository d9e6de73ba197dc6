"""Log-odds ray casting on small analytic cases, and the 3D-to-2D projection on undulating ground."""

import math

import numpy as np
import pytest

from datasets.records import LaserScan2D
from datasets.transforms import se2
from mapping.config import GridConfig, ProjectionConfig
from mapping.errors import MappingError
from mapping.grid import LogOddsGrid
from mapping.projection import estimate_ground, project_scan

RES = 0.05


def observed_often(grid: LogOddsGrid, *args):
    for _ in range(4):  # misses clear a cell, one hit occupies it
        grid.integrate(*args)
    return grid.to_occupancy_grid(border_cells=0)


def cell_centre_distances(grid, xy):
    rc = np.indices(grid.shape).reshape(2, -1).T
    return np.linalg.norm(grid.grid_to_world(rc) - xy, axis=1).reshape(grid.shape)


def test_a_ray_along_a_row_frees_every_cell_before_the_return_and_occupies_the_return():
    grid = observed_often(LogOddsGrid(), [0.025, 0.025], [0.0], [1.0 - RES], [[1.025, 0.025]])
    assert grid.shape == (1, 21) and grid.origin_xy == (0.0, 0.0)
    np.testing.assert_array_equal(grid.data[0], [0] * 20 + [100])


def test_a_diagonal_ray_walks_the_diagonal_cells():
    grid = observed_often(LogOddsGrid(), [0.025, 0.025], [math.pi / 4], [math.sqrt(0.5) - RES], [[0.525, 0.525]])
    assert grid.shape == (11, 11)
    expected = np.full((11, 11), -1)
    expected[np.arange(10), np.arange(10)] = 0
    expected[10, 10] = 100
    np.testing.assert_array_equal(grid.data, expected)


def test_a_beam_without_return_clears_free_space_up_to_the_limit():
    scan = LaserScan2D(0, math.pi / 2, 0.0, [np.inf], 0.1, 30.0)
    grid = LogOddsGrid(GridConfig(no_return_clear_m=0.5))
    for _ in range(4):
        grid.insert_laser_scan(scan, se2(0.025, 0.025, 0.0))
    out = grid.to_occupancy_grid(border_cells=0)
    assert out.shape == (11, 1)
    assert (out.data[:, 0] == 0).all()  # 0.025 + 0.5 m lies in row 10


def test_erroneous_and_too_close_readings_clear_nothing_while_no_return_clears():
    """REP 117: NaN is an erroneous reading, -inf an object too close, +inf nothing in range. A wall
    0.5 m ahead, seen once, then read as NaN or -inf ten times (dust, a hand on the sensor) keeps its
    evidence; before, each such beam cleared no_return_clear_m through it like a beam into the open
    (the wall then held only by the hit-share rule, as after ten +inf readings)."""
    for reading, rays, weak in ((np.nan, 1, False), (-np.inf, 1, False), (np.inf, 11, True)):
        grid = LogOddsGrid(GridConfig(no_return_clear_m=1.0))
        grid.insert_laser_scan(LaserScan2D(0, 0.0, 0.0, [0.5], 0.1, 30.0), se2(0.025, 0.025, 0.0))
        for _ in range(10):
            grid.insert_laser_scan(LaserScan2D(0, 0.0, 0.0, [reading], 0.1, 30.0), se2(0.025, 0.025, 0.0))
        out = grid.to_occupancy_grid(border_cells=0)
        wall = tuple(out.world_to_grid(np.array([0.525, 0.025])))
        assert grid.rays_cast == rays and out.data[wall] == 100, reading
        assert grid.weak_cells(border_cells=0)[wall] == weak, reading


def test_scans_of_only_erroneous_readings_leave_no_map():
    grid = LogOddsGrid()
    for _ in range(5):
        grid.insert_laser_scan(LaserScan2D(0, -1.0, 0.01, np.full(201, np.nan), 0.1, 30.0), se2(0.0, 0.0, 0.0))
    with pytest.raises(MappingError, match="^the grid has no observed cells: no scan reached it$"):
        grid.to_occupancy_grid()


def test_a_full_fan_of_beams_frees_the_disc_and_occupies_its_rim():
    angles = np.radians(np.arange(360.0))
    rim = 0.025 + np.column_stack([np.cos(angles), np.sin(angles)])
    grid = observed_often(LogOddsGrid(), [0.025, 0.025], angles, np.full(360, 1.0 - RES), rim)
    d = cell_centre_distances(grid, [0.025, 0.025])
    assert (grid.data[d <= 0.9] == 0).all()
    assert (grid.data[d > 1.0 + RES] == -1).all()
    occupied = d[grid.data == 100]
    assert occupied.min() >= 1.0 - RES and occupied.max() <= 1.0 + RES
    assert (grid.data == 100).sum() >= 2 * math.pi * 1.0 / RES * 0.9


def test_beams_further_apart_than_the_gap_limit_do_not_fill_the_wedge_between_them():
    grid = observed_often(LogOddsGrid(GridConfig(max_beam_gap_deg=2.0)), [0.025, 0.025], np.radians([0.0, 10.0]),
                 [1.0, 1.0], None)
    wedge = grid.world_to_grid(np.array([0.025 + 0.8 * math.cos(math.radians(5)), 0.025 + 0.8 * math.sin(math.radians(5))]))
    assert grid.data[tuple(wedge)] == -1


def test_the_wedge_between_beams_stops_at_the_nearer_one():
    angles = np.radians(np.arange(0.0, 10.0, 1.0))
    free = np.where(np.arange(10) < 5, 0.5, 2.0)
    grid = observed_often(LogOddsGrid(), [0.025, 0.025], angles, free, None)
    behind = grid.world_to_grid(np.array([0.025 + 1.5 * math.cos(math.radians(4.5)), 0.025 + 1.5 * math.sin(math.radians(4.5))]))
    beyond = grid.world_to_grid(np.array([0.025 + 1.5 * math.cos(math.radians(7)), 0.025 + 1.5 * math.sin(math.radians(7))]))
    assert grid.data[tuple(behind)] == -1 and grid.data[tuple(beyond)] == 0


def test_a_hit_wins_over_a_miss_in_the_same_observation():
    grid = LogOddsGrid()
    grid.integrate([0.025, 0.025], [0.0], [2.0], [[0.525, 0.025]])
    r, c = grid.global_cells(np.array([[0.525, 0.025]]))[0] - grid.offset_rc
    assert grid.log_odds[r, c] == pytest.approx(0.85)
    assert grid.log_odds[r, c - 1] == pytest.approx(-0.2) and grid.log_odds[r, c + 1] == pytest.approx(-0.2)


def test_the_grid_grows_in_every_direction_and_keeps_cells_aligned_to_the_resolution():
    grid = LogOddsGrid(GridConfig(grow_margin_m=0.2))
    grid.integrate([0.01, 0.01], [0.0], [0.5], [[0.61, 0.01]])
    grid.integrate([-2.99, -1.99], [math.pi], [0.5], [[-3.61, -1.99]])
    out = grid.to_occupancy_grid(border_cells=0)
    assert np.allclose(np.array(out.origin_xy) / RES, np.round(np.array(out.origin_xy) / RES))
    assert out.shape == (41, 86)
    assert out.data[tuple(out.world_to_grid(np.array([0.61, 0.01])))] == 100
    assert out.data[tuple(out.world_to_grid(np.array([-3.61, -1.99])))] == 100


def test_log_odds_saturate_at_their_limits():
    grid = LogOddsGrid(GridConfig(min_log_odds=-2.0, max_log_odds=3.5))
    for _ in range(50):
        grid.integrate([0.025, 0.025], [0.0], [1.0], [[2.025, 0.025]])
    assert grid.log_odds.max() == pytest.approx(3.5) and grid.log_odds.min() == pytest.approx(-2.0)


def test_a_cell_hit_in_a_quarter_of_its_observations_is_occupied_whatever_the_order():
    for order in (np.r_[np.ones(10), np.zeros(30)], np.r_[np.zeros(30), np.ones(10)]):
        grid = LogOddsGrid()
        for hit in order:  # the cell at x = 1.025 is hit or passed through
            grid.integrate([0.025, 0.025], [0.0], [1.0 - RES if hit else 2.0], [[1.025, 0.025]] if hit else None)
        out = grid.to_occupancy_grid(border_cells=0)
        assert out.data[tuple(out.world_to_grid(np.array([1.025, 0.025])))] == 100


def test_a_laser_scan_is_rotated_by_the_sensor_yaw():
    scan = LaserScan2D(0, 0.0, 0.0, [1.0], 0.1, 30.0)
    grid = LogOddsGrid()
    grid.insert_laser_scan(scan, se2(1.0, 2.0, math.pi / 2))
    out = grid.to_occupancy_grid(border_cells=0)
    assert out.data[tuple(out.world_to_grid(np.array([1.0, 3.0])))] == 100


def test_an_empty_grid_cannot_be_exported():
    with pytest.raises(MappingError, match="^the grid has no observed cells: no scan reached it$"):
        LogOddsGrid().to_occupancy_grid()


def test_a_non_finite_sensor_position_is_refused():
    with pytest.raises(MappingError, match=r"^sensor position must be finite, got \[nan, 0.0\]$"):
        LogOddsGrid().integrate([np.nan, 0.0], [0.0], [1.0])


# --- 3D to 2D ------------------------------------------------------------------------------

def ground_height(x, y):
    return 0.35 * np.sin(x / 3.0) + 0.25 * np.cos(y / 2.5) + 0.05 * x  # undulating and sloping


TRUNKS = np.array([[4.0, 2.0], [7.0, 2.0], [10.0, 2.0], [4.0, -2.0], [7.0, -2.0], [10.0, -2.0], [13.0, -2.0]])


def synthetic_scan(sensor_xy, sensor_height_m=1.0, seed=0):
    """A 16-beam sweep over undulating ground, 0.1 m trunks 1.0 m tall and a canopy from 2.4 m to
    3.2 m above the ground around each trunk. -> (N, 3) points, sensor (3,), ground under robot (3,)."""
    rng = np.random.default_rng(seed)
    sx, sy = sensor_xy
    sensor = np.array([sx, sy, ground_height(sx, sy) + sensor_height_m])
    # ground: each downward beam meets the ground (solved by fixed-point iteration)
    elevations = np.radians(np.arange(-15.0, 0.0, 2.0))
    azimuth = np.radians(np.arange(0.0, 360.0, 0.4))
    el, az = [a.ravel() for a in np.meshgrid(elevations, azimuth)]
    r = np.full(el.shape, 5.0)
    for _ in range(30):
        x, y = sx + r * np.cos(az), sy + r * np.sin(az)
        r = np.clip((sensor[2] - ground_height(x, y)) / np.tan(-el), 0.1, 60.0)
    x, y = sx + r * np.cos(az), sy + r * np.sin(az)
    ground = np.column_stack([x, y, ground_height(x, y)])
    ground = ground[r < 25.0]
    parts = [ground]
    for tx, ty in TRUNKS:
        g = ground_height(tx, ty)
        facing = math.atan2(sy - ty, sx - tx) + rng.uniform(-1.2, 1.2, 300)
        parts.append(np.column_stack([tx + 0.05 * np.cos(facing), ty + 0.05 * np.sin(facing), g + rng.uniform(0.0, 1.0, 300)]))
        blob = rng.normal(size=(400, 3)) * [0.6, 0.6, 0.2]
        parts.append(np.column_stack([tx + blob[:, 0], ty + blob[:, 1], g + 2.8 + blob[:, 2].clip(-0.4, 0.4)]))
    points = np.vstack(parts) + rng.normal(0.0, 0.01, (sum(len(p) for p in parts), 3))
    return points, sensor, np.array([sx, sy, ground_height(sx, sy)])


@pytest.mark.parametrize("sensor_xy", [(8.0, 0.0), (2.0, 0.3), (13.0, 0.0), (5.5, 1.0)])
def test_the_local_ground_follows_undulating_terrain_where_it_is_seen(sensor_xy):
    points, _, under = synthetic_scan(sensor_xy)
    surface = estimate_ground(points, under, ProjectionConfig())
    seen = np.abs(points[:, 2] - ground_height(points[:, 0], points[:, 1])) < 0.05
    error = surface.height_at(points[seen, :2]) - ground_height(points[seen, 0], points[seen, 1])
    assert np.sqrt(np.mean(error ** 2)) < 0.04
    assert np.mean(np.abs(error) < 0.08) >= 0.95


@pytest.mark.parametrize("sensor_xy", [(8.0, 0.0), (2.0, 0.3), (13.0, 0.0)])
def test_projection_paints_trunks_but_neither_ground_nor_canopy(sensor_xy):
    points, sensor, under = synthetic_scan(sensor_xy)
    scan = project_scan(points, sensor, under, ProjectionConfig(), GridConfig())
    to_trunk = np.linalg.norm(scan.obstacles_xy[:, None, :] - TRUNKS[None], axis=2)
    stray = to_trunk.min(axis=1) > 0.1  # ground or canopy painted as obstacle
    assert stray.sum() <= 0.005 * scan.obstacles_xy.shape[0]
    per_trunk = np.bincount(to_trunk.argmin(axis=1)[~stray], minlength=len(TRUNKS))
    assert (per_trunk >= 0.6 * 300).all()  # every trunk painted (points 0.2..1.0 m of 0..1.0 m)
    seen_ground = np.abs(points[:, 2] - ground_height(points[:, 0], points[:, 1])) < 0.05
    assert scan.n_ground >= 0.93 * seen_ground.sum()


def test_ground_returns_clear_free_space_and_trunks_stop_it():
    points, sensor, under = synthetic_scan((8.0, 0.0))
    scan = project_scan(points, sensor, under, ProjectionConfig(), GridConfig())
    towards = np.arctan2(TRUNKS[:, 1] - 0.0, TRUNKS[:, 0] - 8.0)
    bins = np.argmin(np.abs(np.angle(np.exp(1j * (scan.angles_rad[None] - towards[:, None])))), axis=1)
    distance = np.linalg.norm(TRUNKS - [8.0, 0.0], axis=1)
    assert np.all(scan.free_ranges_m[bins] <= distance - 0.05 + 1e-6)
    assert np.median(scan.free_ranges_m) > 5.0


def test_an_empty_scan_cannot_be_projected():
    with pytest.raises(MappingError, match="^empty scan: no finite points to project$"):
        project_scan(np.full((3, 3), np.nan), np.zeros(3), np.zeros(3), ProjectionConfig(), GridConfig())


def test_merging_two_grids_equals_integrating_both_observations_into_one():
    one, left, right = LogOddsGrid(), LogOddsGrid(), LogOddsGrid()
    observations = [([0.0, 0.0], np.radians(np.arange(0, 90, 1.0)), np.full(90, 2.0), None),
                    ([5.0, 3.0], np.radians(np.arange(180, 270, 1.0)), np.full(90, 1.5), [[4.0, 2.0]])]
    for obs in observations:
        one.integrate(*obs)
    left.integrate(*observations[0])
    right.integrate(*observations[1])
    left.merge(right)
    a, b = one.to_occupancy_grid(), left.to_occupancy_grid()
    assert a.origin_xy == b.origin_xy
    np.testing.assert_array_equal(a.data, b.data)


def test_a_cell_hit_once_and_passed_through_often_is_kept_by_the_hit_share_rule_only():
    grid = LogOddsGrid(GridConfig(min_hit_share=0.05))
    grid.integrate([0.025, 0.025], [0.0], [1.0 - RES], [[1.025, 0.025]])  # one hit ...
    for _ in range(10):  # ... and ten rays through the cell
        grid.integrate([0.025, 0.025], [0.0], [2.0])
    cell = tuple(grid.global_cells(np.array([[1.025, 0.025]]))[0] - grid.offset_rc)
    assert grid.hits[cell] == 1 and grid.misses[cell] == 10
    assert grid.to_occupancy_grid(border_cells=0, min_hit_share=1.0).data[0, 20] == 0
    assert grid.to_occupancy_grid(border_cells=0).data[0, 20] == 100  # 1 of 11 >= 5 %
    assert grid.to_occupancy_grid(border_cells=0, min_hit_share=0.1).data[0, 20] == 0
    weak = grid.weak_cells(border_cells=0)
    assert weak[0, 20] and weak.sum() == 1


def test_the_endpoint_guard_keeps_the_cells_next_to_a_return_from_being_cleared():
    grid = LogOddsGrid(GridConfig(endpoint_guard_cells=1))
    grid.integrate([0.025, 0.025], [0.0], [2.0], [[1.025, 0.025]])
    r, c = grid.global_cells(np.array([[1.025, 0.025]]))[0] - grid.offset_rc
    assert grid.misses[r, c - 1] == 0 and grid.misses[r, c + 1] == 0 and grid.misses[r, c - 2] == 1


def test_a_beam_glancing_off_a_wall_stops_clearing_earlier():
    # a wall along y = 1 seen from the origin at shallow angles
    angles = np.radians(np.arange(20.0, 30.0, 0.5))
    ranges = 1.0 / np.sin(angles)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    ends = ranges[:, None] * directions
    from mapping.grid import grazing_shortening_m

    early = grazing_shortening_m(directions, ends, np.ones(len(angles), bool), RES, 0.5)
    np.testing.assert_allclose(early[1:-1], RES / np.tan(angles[1:-1]), rtol=0.05)
