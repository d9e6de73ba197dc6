"""The offline navigation loop stops while its localiser says it is lost, as the live navigator does:
zero velocity, the stop counted and said; the mission goes on once the estimate is trusted again."""

import dataclasses

import numpy as np

from navigation.closed_loop import run_mission
from navigation.config import LocalisationConfig, MissionConfig, NavigationConfig
from navigation.experiments import corridor, framed
from navigation.localisation import NoisyGroundTruth
from navigation.map_world import MapRobot, MapWorld
from navigation.mission import Waypoint
from navigation.navigate_job import simulated_plant


class LostDuring:
    """Ground truth (no noise) that flags itself lost on the updates numbered in `lost_updates`."""

    def __init__(self, truth, lost_updates):
        self.inner = NoisyGroundTruth(truth, LocalisationConfig(method="ground-truth", noise_xy_m=0.0, noise_yaw_deg=0.0))
        self.lost_updates, self.updates = set(lost_updates), 0

    def update(self, odometry, scan=None, T_base_sensor=None):
        self.updates += 1
        fix = self.inner.update(odometry, scan, T_base_sensor)
        return fix._replace(lost=self.updates in self.lost_updates)


def drive(lost_updates, max_duration_s=60.0):
    grid = framed(corridor())
    world = MapWorld(grid, 65, seed=0)
    robot = MapRobot(world, simulated_plant(grid, (2.0, 2.5), 0.0, 0))
    cfg = dataclasses.replace(NavigationConfig(), mission=MissionConfig(max_duration_s=max_duration_s))
    return run_mission(grid, [Waypoint(12.0, 2.5, 0.0)], robot, LostDuring(robot.true_pose, lost_updates), cfg)


def test_the_robot_is_commanded_to_stand_still_while_the_estimate_is_lost_and_drives_on_after():
    lost = range(41, 71)   # 3 s lost, 4 s into the drive (cruising)
    summary, log = drive(lost)
    arrays, modes = log.arrays(), np.array(log.mode)
    steps = np.flatnonzero(modes == "lost")
    assert steps.tolist() == list(range(40, 70))
    assert np.all(arrays["command"][steps] == 0.0)
    assert np.all(arrays["lost"][steps]) and not arrays["lost"][70:].any()
    assert arrays["command"][39, 0] > 0.3   # driving before
    # The plant brakes: standing still within 1.5 s, and not a millimetre on after that.
    assert abs(arrays["velocity"][55, 0]) < 0.01
    standing = arrays["true_pose"][55:70, :2]
    assert np.hypot(*(standing - standing[0]).T).max() < 0.005
    assert summary["stopped_lost_steps"] == 30 and abs(summary["stopped_lost_s"] - 3.0) < 1e-9
    assert summary["localisation_lost_s"] > 2.9
    assert summary["status"] == "completed" and summary["waypoints_reached"] == 1
    stop = summary["waypoints"][0]
    assert abs(stop["lateral_m"]) < 0.05 and abs(stop["longitudinal_m"]) < 0.10
    # The same mission never lost: about the 3 s stood still longer (measured 2.8 s: it brakes and starts again).
    never, _ = drive(())
    assert never["stopped_lost_steps"] == 0 and never["stopped_lost_s"] == 0.0
    assert 2.5 <= summary["duration_s"] - never["duration_s"] <= 3.5


def test_a_localiser_lost_from_the_start_never_moves_the_robot_and_the_timeout_says_why():
    summary, log = drive(range(1, 10_000), max_duration_s=5.0)
    assert summary["status"] == "timeout"
    assert summary["reason"] == "waypoint 0 not reached within 5 s (stopped 5.1 s of it while the localiser was lost)"
    assert summary["driven_length_m"] < 1e-3
    assert set(log.mode) == {"lost"}
