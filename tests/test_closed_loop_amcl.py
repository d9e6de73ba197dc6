"""The navigation loop localised by AMCL from what the robot has (wheel odometry, scans), on a short
orchard mission in a world made from the map, against the truth of the simulator's plant."""

import dataclasses

import numpy as np
import pytest

from datasets.records import LaserScan2D, WheelOdometry
from navigation.closed_loop import run_mission
from navigation.config import LocalisationConfig, MissionConfig, NavigationConfig
from navigation.errors import LocalisationStartError
from navigation.localisation import AmclLocaliser, OdometryHistory, make_localiser
from navigation.map_world import MapRobot, MapWorld
from navigation.mission import Waypoint
from navigation.navigate_job import simulated_plant
from navigation.experiments import framed, map_world_localisation
from navigation.synthetic_maps import orchard_grid

START = np.array([2.5, 2.0, 0.0])
WAYPOINTS = [Waypoint(8.0, 2.0, 0.0, 1.0), Waypoint(17.5, 2.0, np.pi / 2, 0.0)]  # along an alley, turn at its end


class Recording:
    """A localiser that keeps what the loop hands it and answers with another localiser's estimate."""

    def __init__(self, inner):
        self.inner, self.calls = inner, []

    def update(self, odometry, scan=None, T_base_sensor=None):
        self.calls.append((odometry, scan, T_base_sensor))
        return self.inner.update(odometry, scan, T_base_sensor)


@pytest.fixture(scope="module")
def amcl_run():
    grid = framed(orchard_grid(20.0, 12.0, seed=2))
    cfg = dataclasses.replace(NavigationConfig(), mission=MissionConfig(max_duration_s=45.0),
                              localisation=map_world_localisation())  # a planar laser on map cells
    robot = MapRobot(MapWorld(grid, seed=2), simulated_plant(grid, START[:2], START[2], seed=2))
    localiser = Recording(make_localiser(cfg.localisation, grid, START, robot.true_pose))
    summary, log = run_mission(grid, WAYPOINTS, robot, localiser, cfg)
    return summary, log, localiser, robot


def test_amcl_in_the_loop_stops_on_the_waypoints_without_collision(amcl_run):
    summary, _, _, _ = amcl_run
    assert summary["status"] == "completed" and summary["waypoints_reached"] == 2
    assert not summary["collided"] and summary["closest_obstacle_m"] > 0.0
    for stop in summary["waypoints"]:
        assert abs(stop["lateral_m"]) < 0.05
        assert abs(stop["longitudinal_m"]) < 0.08
        assert abs(stop["heading_deg"]) < 2.0


def test_amcl_in_the_loop_tracks_the_true_pose_while_odometry_drifts(amcl_run):
    summary, log, _, robot = amcl_run
    assert summary["localisation_rmse_m"] < 0.05
    assert summary["localisation_max_m"] < 0.12
    assert summary["localisation_yaw_rmse_deg"] < 1.0
    assert summary["localisation_lost_s"] == 0.0
    # Dead reckoning alone would be this far off by the end: the filter corrects it.
    odom = robot.wheel_odometry().T_odom_base
    truth = robot.true_pose()
    c, s = np.cos(START[2]), np.sin(START[2])
    dead_reckoned = START[:2] + np.array([[c, -s], [s, c]]) @ odom[:2, 3]
    assert np.hypot(*(dead_reckoned - truth[:2])) > 2 * summary["localisation_rmse_m"]


def test_the_loop_hands_the_localiser_odometry_and_scans_never_the_true_pose(amcl_run):
    _, log, localiser, _ = amcl_run
    odometry, scans, mounts = zip(*localiser.calls)
    assert all(isinstance(o, WheelOdometry) for o in odometry)
    moving = [s for s in scans if s is not None]
    assert all(isinstance(s, LaserScan2D) and s.frame == "base_link" for s in moving)
    assert len(moving) == len(log.mode) - log.mode.count("dwell")  # a scan every control step but the dwell
    stamps = np.array([o.stamp_ns for o in odometry])
    assert np.all(np.diff(stamps) >= 0) and stamps[-1] > stamps[0]
    np.testing.assert_allclose([m for m in mounts if m is not None][0], np.eye(4))


def test_odometry_is_interpolated_to_the_time_a_scan_stands_for():
    history = OdometryHistory()
    for k in range(5):
        T = np.eye(4)
        T[0, 3], yaw = 0.1 * k, 0.2 * k
        T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
        history.add(WheelOdometry(k * 100_000_000, T))
    np.testing.assert_allclose(history.at(250_000_000), [0.25, 0.0, 0.5])
    np.testing.assert_allclose(history.at(900_000_000), [0.4, 0.0, 0.8])  # held after the last


def test_amcl_refuses_a_start_inside_a_tree_in_one_line():
    grid = framed(orchard_grid(20.0, 12.0, seed=2))
    occupied = np.argwhere(grid.data == 100)[0]
    x, y = grid.grid_to_world(occupied)
    with pytest.raises(LocalisationStartError, match=r"cannot start AMCL at the mission's start: initial pose "
                                                     r"\(.*\) lies inside an obstacle"):
        AmclLocaliser(grid, np.array([x, y, 0.0]), LocalisationConfig())


def test_an_unknown_localisation_method_is_named():
    from datasets.config import from_dict

    with pytest.raises(Exception, match=r"unknown localisation method 'slam' \(known: amcl, ground-truth\)"):
        from_dict(LocalisationConfig, {"method": "slam"})


def test_the_filter_sees_only_the_surfaces_of_obstacles_on_cells_twice_as_fine():
    from datasets.records import OccupancyGrid
    from navigation.localisation import surface_map

    data = np.zeros((20, 40), np.int8)
    data[:, 30:] = OccupancyGrid.OCCUPIED   # a 0.5 m thick wall facing free space at x = 1.5 m
    data[:, 35:] = OccupancyGrid.UNKNOWN    # ... of which the back is unknown
    data[:, 32:35] = OccupancyGrid.OCCUPIED
    surface = surface_map(OccupancyGrid(data, 0.05, (1.0, 2.0)))
    assert surface.resolution_m == 0.025 and surface.shape == (40, 80) and surface.origin_xy == (1.0, 2.0)
    occupied_cols = np.flatnonzero((surface.data == OccupancyGrid.OCCUPIED).any(axis=0))
    np.testing.assert_array_equal(occupied_cols, [60])  # one fine cell at the face, x 1.500..1.525 m
    assert (surface.data[:, 61:70] == OccupancyGrid.UNKNOWN).all() and (surface.data[:, :60] == 0).all()
