"""The closed loop's simulated scans are sliced as offline orchard-localize slices a bag's sweeps
(mapping.scan_slice) and levelled on the base's tilt from the simulated IMU (slam.base_tilt, as the
live localiser: navigation.sim_levelling), never on the plant's own attitude: on a 6 %/3 % slope
AMCL tracks the robot as on level ground; on level ground a noise-free IMU changes nothing."""

import dataclasses

import numpy as np
import pytest

from datasets.sim import ClosedLoopSim, scenario_config
from navigation.closed_loop import run_mission
from navigation.config import MissionConfig, NavigationConfig
from navigation.localisation import AmclLocaliser
from navigation.mission import Waypoint
from navigation.sim_world import SimRobot

START = (-3.0, 2.0, 0.0)


def sim_on(imu_noise: bool = True, imu: bool = True, **ground) -> ClosedLoopSim:
    cfg = scenario_config("waypoints", seed=0)
    world = dataclasses.replace(cfg.world, ground=dataclasses.replace(cfg.world.ground, **ground))
    cfg = dataclasses.replace(cfg, world=world, imu=dataclasses.replace(cfg.imu, noise=imu_noise, enabled=imu))
    return ClosedLoopSim(cfg, start_xy=START[:2], start_yaw_rad=START[2])


def drive_on_the_slope(level_sweeps: bool) -> dict:
    sim = sim_on(slope_x=0.06, slope_y=0.03)
    grid = sim.ground_truth_map()
    cfg = dataclasses.replace(NavigationConfig(), mission=MissionConfig(max_duration_s=60.0))
    summary, _ = run_mission(grid, [Waypoint(10.0, 2.0, 0.0)], SimRobot(sim, level_sweeps),
                             AmclLocaliser(grid, np.array(START)), cfg)
    return summary


@pytest.mark.parametrize("level_sweeps, rmse_range_m", [(True, (0.0, 0.04)), (False, (0.07, 1.0))])
def test_on_a_steep_slope_levelled_scans_track_the_robot_and_unlevelled_ones_lean_off(level_sweeps, rmse_range_m):
    summary = drive_on_the_slope(level_sweeps)   # 13 m up a 6 % / 3 % slope, LiDAR 0.8 m up
    assert summary["status"] == "completed" and not summary["collided"]
    lo, hi = rmse_range_m
    # measured 0.0260 levelled on the IMU (0.0231 on the plant's true attitude), 0.1015 not
    assert lo <= summary["localisation_rmse_m"] <= hi
    if level_sweeps:
        assert summary["localisation_max_m"] < 0.07     # measured 0.050 (0.146 not levelled)
        stop = summary["waypoints"][0]
        assert abs(stop["lateral_m"]) < 0.05 and abs(stop["longitudinal_m"]) < 0.05


def test_on_level_ground_a_noise_free_imu_leaves_the_scan_as_it_stands():
    flat = dict(slope_x=0.0, slope_y=0.0, undulation_amplitude_m=0.0, bump_count_per_100m2=0.0)
    levelled, T_a = SimRobot(sim_on(imu_noise=False, **flat), True).scan()
    as_stands, T_b = SimRobot(sim_on(imu_noise=False, **flat), False).scan()
    assert np.array_equal(levelled.ranges_m, as_stands.ranges_m) and np.array_equal(T_a, T_b)
    assert np.isfinite(levelled.ranges_m).sum() > 100


def tilt_error_deg(robot: SimRobot) -> float:
    """The angle between the vertical the robot's IMU gives now and the true one, both in base_link."""
    up_true = robot.sim.pose()[2, :3]
    up_imu = robot.imu.rotation_at(int(round(robot.sim.plant.t_s * 1e9))).T @ [0.0, 0.0, 1.0]
    return float(np.degrees(np.arccos(np.clip(up_imu @ up_true, -1.0, 1.0))))


def test_the_slice_is_levelled_on_the_imu_not_on_the_plants_attitude():
    robot = SimRobot(sim_on(slope_x=0.06, slope_y=0.03), True)
    assert robot.levelling == "the simulated IMU, 0.5 s windows"
    up_base = robot.sim.pose()[2, :3]
    assert np.degrees(np.arccos(up_base[2])) > 3.0   # the base stands 3.8 deg off the vertical
    errors = [tilt_error_deg(robot)]                 # standing: the window before the mission
    for _ in range(40):                              # 4 s up the slope, turning
        robot.step(0.6, 0.15, 0.1)
        errors.append(tilt_error_deg(robot))
    # The IMU's white noise and turn-on biases, the window's lag and the wheels' view of the
    # acceleration: near the truth (3.8 deg off when not levelled), never the truth itself.
    assert 0.1 < np.median(errors) < 0.8 and max(errors) < 1.5   # measured median 0.46, max 0.93 deg
    noise_free = SimRobot(sim_on(imu_noise=False, slope_x=0.06, slope_y=0.03), True)
    assert tilt_error_deg(noise_free) < 1e-6          # standing: gravity alone
    scan, T_base_slice = noise_free.scan()
    # The slice's origin: the LiDAR's place turned into the level frame (x, y only).
    from slam.base_tilt import level_rotation

    lidar_level = level_rotation(up_base[None])[0] @ noise_free.sim.mounts["lidar_link"][:3, 3]
    assert np.allclose(T_base_slice[:2, 3], lidar_level[:2], atol=1e-6)
    assert abs(T_base_slice[0, 3] - noise_free.sim.mounts["lidar_link"][0, 3]) > 0.01   # 0.8 m up leans > 1 cm


def test_a_simulated_robot_without_an_imu_slices_its_sweeps_as_they_stand():
    robot = SimRobot(sim_on(imu=False, slope_x=0.06, slope_y=0.03), True)
    as_stands = SimRobot(sim_on(slope_x=0.06, slope_y=0.03), False)
    assert robot.levelling == "none (the simulated robot has no IMU)"
    assert np.array_equal(robot.scan()[0].ranges_m, as_stands.scan()[0].ranges_m)
