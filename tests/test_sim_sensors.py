"""The simulator's physics and sensors against analytic answers: ray casting, IMU, plant, terrain."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from datasets.errors import ConfigError
from datasets.sim import ObstacleConfig, scenario_config
from datasets.sim import meshes
from datasets.sim.config import ImuConfig, LidarConfig, RobotConfig
from datasets.sim.errors import SimError
from datasets.sim.imu import ImuModel
from datasets.sim.lidar import LidarModel
from datasets.sim.motion import Motion
from datasets.sim.robot import SkidSteerPlant, terrain_attitude
from datasets.sim.scenarios import plan
from datasets.sim.trajectories import drive, motion_from_log
from datasets.sim.world import World
from datasets.transforms import from_xyz_rpy

NOISELESS = dict(range_noise_m=0.0, dropout_probability=0.0)


def scene_of(*solids):
    """A RaycastingScene of (vertices, triangles) meshes, reflectivity 0.5 each, hard surfaces."""
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    for vertices, triangles in solids:
        scene.add_triangles(o3d.core.Tensor(vertices.astype(np.float32)), o3d.core.Tensor(triangles.astype(np.uint32)))
    return scene, np.tile(np.float32([0.5, 0.0]), (len(solids) + 1, 1))


def wall_at(x_m: float):
    vertices, triangles = meshes.box((0.2, 40.0, 20.0))
    return meshes.place(vertices, (x_m + 0.1, 0.0, -10.0)), triangles


def straight_motion(speed_mps: float, duration_s: float = 2.0) -> Motion:
    t = np.linspace(0, duration_s, 201)
    xyz = np.column_stack([speed_mps * t, np.zeros_like(t), np.zeros_like(t)])
    return Motion(t, xyz, np.zeros_like(xyz))


def test_a_wall_in_front_is_measured_at_its_distance_over_the_cosines():
    lidar = LidarModel(LidarConfig(**NOISELESS))
    scan = lidar.sweep_at(scene_of(wall_at(5.0)), np.eye(4), noise=False)
    forward = np.abs(np.arctan2(scan.points[:, 1], scan.points[:, 0])) < np.radians(30)
    p = scan.points[forward]
    assert forward.sum() > 16 * 250
    np.testing.assert_allclose(p[:, 0], 5.0, atol=1e-4)
    elevation = np.radians(np.asarray(LidarConfig().elevations_deg))[scan.ring[forward]]
    expected = 5.0 / (np.cos(elevation) * np.cos(np.arctan2(p[:, 1], p[:, 0])))
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), expected, atol=2e-4)


def test_a_cylinder_is_seen_at_its_radius_across_its_angular_width():
    radius, distance = 0.1, 3.0
    vertices, triangles = meshes.cylinder(radius, 4.0, segments=256)
    lidar = LidarModel(LidarConfig(**NOISELESS, azimuth_step_deg=0.05))
    scan = lidar.sweep_at(scene_of((meshes.place(vertices, (distance, 0.0, -2.0)), triangles)), np.eye(4), noise=False)
    level = scan.ring == 7  # the -1 deg beam
    p = scan.points[level]
    np.testing.assert_allclose(np.hypot(p[:, 0] - distance, p[:, 1]), radius, atol=2e-4)
    width_rad = np.ptp(np.arctan2(p[:, 1], p[:, 0]))
    assert width_rad == pytest.approx(2 * np.arcsin(radius / distance), abs=np.radians(0.1))
    assert np.linalg.norm(p, axis=1).min() == pytest.approx((distance - radius) / np.cos(np.radians(1.0)), abs=1e-3)


def test_every_point_of_a_moving_sweep_is_measured_from_the_pose_at_its_own_time():
    speed = 2.0
    motion = straight_motion(speed)
    lidar = LidarModel(LidarConfig(**NOISELESS))
    scan = lidar.sweep(scene_of(wall_at(5.0)), motion, np.eye(4), 0.5, noise=False)
    t = scan.point_stamps_ns / 1e9
    assert t.min() >= 0.5 and t.max() < 0.6 and np.all(np.diff(t) >= 0)
    front = np.abs(np.arctan2(scan.points[:, 1], scan.points[:, 0])) < np.radians(40)
    # In the map frame every point lies on the wall only when placed with its own time's pose.
    x_map = scan.points[front, 0] + speed * t[front]
    np.testing.assert_allclose(x_map, 5.0, atol=2e-4)
    x_one_pose = scan.points[front, 0] + speed * 0.5
    # ...one pose for the sweep smears the wall by the distance driven while the head turned 80 deg.
    assert np.ptp(x_one_pose) == pytest.approx(speed * 0.1 * 80 / 360, rel=0.05)


def test_range_noise_and_dropouts_follow_the_settings():
    lidar = LidarModel(LidarConfig(range_noise_m=0.02, dropout_probability=0.1), seed=3)
    truth = LidarModel(LidarConfig(**NOISELESS)).sweep_at(scene_of(wall_at(5.0)), np.eye(4), noise=False)
    noisy = lidar.sweep_at(scene_of(wall_at(5.0)), np.eye(4))
    assert len(noisy) / len(truth) == pytest.approx(0.9, abs=0.01)
    forward = np.abs(noisy.points[:, 1]) < 1.0
    assert np.std(noisy.points[forward, 0] - 5.0 * 1.0) == pytest.approx(0.02, rel=0.15)
    assert noisy.intensity.min() >= 0 and noisy.intensity.max() <= 255


def test_beams_reach_into_the_canopy_by_the_foliage_depth():
    from datasets.sim.world import PENETRATION_M

    vertices, triangles = meshes.box((2.0, 40.0, 20.0))
    scene, table = scene_of((meshes.place(vertices, (6.0, 0.0, -10.0)), triangles))
    table[:, 1] = PENETRATION_M["canopy"]
    lidar = LidarModel(LidarConfig(range_noise_m=0.0, dropout_probability=0.0), seed=1)
    scan = lidar.sweep_at((scene, table), np.eye(4))
    x = scan.points[np.abs(scan.points[:, 1]) < 0.5, 0]
    assert x.min() >= 5.0 - 1e-4
    assert np.mean(x - 5.0) == pytest.approx(PENETRATION_M["canopy"], rel=0.1)


def calibration_motion(duration_s=30.0):
    cfg = scenario_config("calibration", duration_s=duration_s)
    world = World(cfg.world, cfg.seed)
    start, yaw, controller = plan(cfg, world)
    plant = SkidSteerPlant(cfg.robot, world.ground, start, yaw, seed=cfg.seed)
    return motion_from_log(drive(plant, controller, cfg.duration_s), plant), cfg


def integrate_imu(gyro, accel, dt, R0, p0, v0, gravity):
    """Second-order strapdown integration of (N, 3) samples from a known initial state."""
    R, p, v = R0, p0, v0
    g = np.array([0.0, 0.0, -gravity])
    for k in range(len(gyro) - 1):
        w = 0.5 * (gyro[k] + gyro[k + 1]) * dt + np.cross(gyro[k], gyro[k + 1]) * dt * dt / 12
        R_next = R @ Rotation.from_rotvec(w).as_matrix()
        a0, a1 = R @ accel[k] + g, R_next @ accel[k + 1] + g
        p = p + v * dt + (a0 / 3 + a1 / 6) * dt * dt
        v = v + 0.5 * (a0 + a1) * dt
        R = R_next
    return R, p


def test_noise_free_imu_samples_integrate_back_to_the_ground_truth_over_10_s():
    motion, cfg = calibration_motion()
    T_base_imu = from_xyz_rpy(0.1, 0.05, 0.8, 0.1, -0.05, 1.57)
    imu = ImuModel(ImuConfig(noise=False), T_base_imu)
    t = 2.0 + np.arange(2001) / 200.0  # the spins on the slope, then the first figure-eight
    s = imu.samples(motion, t)
    R, p, v, *_ = motion.frame_kinematics(t, T_base_imu)
    assert np.abs(s["gyro"]).max() > 0.5  # the window really turns
    R_end, p_end = integrate_imu(s["gyro"], s["accel"], 1 / 200, R[0], p[0], v[0], imu.cfg.gravity_mps2)
    assert np.linalg.norm(p_end - p[-1]) < 0.01
    assert np.degrees(np.linalg.norm(Rotation.from_matrix(R_end.T @ R[-1]).as_rotvec())) < 0.1


def test_an_imu_at_rest_reads_gravity_with_the_configured_noise():
    motion, _ = calibration_motion(3.0)
    cfg = ImuConfig(gyro_bias_random_walk=0.0, accel_bias_random_walk=0.0)
    imu = ImuModel(cfg, np.eye(4), seed=2)
    t = np.arange(300) / 200.0  # the scenario stands still for its first 2 s
    s = imu.samples(motion, t)
    R = motion.pose(t)[:, :3, :3]
    expected = np.einsum("nji,j->ni", R, [0, 0, cfg.gravity_mps2]) + s["accel_bias"]
    assert np.std(s["accel"] - expected) == pytest.approx(cfg.accel_noise_density * np.sqrt(200), rel=0.1)
    assert np.std(s["gyro"] - s["gyro_bias"]) == pytest.approx(cfg.gyro_noise_density * np.sqrt(200), rel=0.1)
    np.testing.assert_allclose(np.linalg.norm(expected - s["accel_bias"], axis=1), cfg.gravity_mps2, atol=1e-9)


def test_a_positive_imu_time_offset_stamps_samples_late():
    motion, _ = calibration_motion(3.0)
    t = np.arange(10) / 200.0
    s = ImuModel(ImuConfig(time_offset_s=0.015, noise=False), np.eye(4)).samples(motion, t)
    np.testing.assert_array_equal(s["stamps_ns"], np.round(t * 1e9).astype(np.int64) + 15_000_000)


def test_the_plant_keeps_to_its_speed_and_acceleration_limits():
    cfg = scenario_config("orchard-rows")
    world = World(cfg.world, 0)
    plant = SkidSteerPlant(cfg.robot, world.ground, (-3.0, 2.0), 0.0)
    speeds = [plant.step(2.0, 0.0, 0.01).wheel_v_mps for _ in range(300)]
    assert max(speeds) == pytest.approx(cfg.robot.max_speed_mps, abs=1e-6)
    assert np.diff(speeds).max() / 0.01 <= cfg.robot.max_accel_mps2 + 1e-9
    braking = [plant.step(0.0, 0.0, 0.01).wheel_v_mps for _ in range(100)]
    assert -np.diff(braking).max() >= 0 and -np.diff(np.r_[speeds[-1], braking]).max() / 0.01 <= cfg.robot.max_decel_mps2 + 1e-9


def test_skid_steer_slip_makes_the_chassis_turn_less_than_the_wheels_say():
    cfg = scenario_config("orchard-rows")
    world = World(cfg.world, 0)
    robot = RobotConfig(slip_noise=0.0)
    plant = SkidSteerPlant(robot, world.ground, (-3.0, 2.0), 0.0)
    for _ in range(200):
        state = plant.step(0.0, 0.5, 0.01)
    assert state.wheel_omega_radps == pytest.approx(0.5, abs=1e-3)
    assert state.omega_radps == pytest.approx(0.5 * (1 - robot.turn_slip), abs=1e-3)


def test_the_robot_rests_on_the_terrain_and_tilts_with_it():
    motion, cfg = calibration_motion(30.0)
    world = World(cfg.world, cfg.seed)
    t = np.linspace(0, 30, 601)
    T = motion.pose(t)
    x, y = T[:, 0, 3], T[:, 1, 3]
    yaw = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    z, roll, pitch = terrain_attitude(world.ground, cfg.robot, x, y, yaw)
    np.testing.assert_allclose(T[:, 2, 3], z, atol=2e-3)
    # The calibration hill tilts the robot by several degrees; the base z axis is the footprint's normal.
    tilt_deg = np.degrees(np.arccos(np.clip(T[:, 2, 2], -1, 1)))
    assert tilt_deg.max() > 5.0
    assert np.degrees(np.abs(Rotation.from_matrix(T[:, :3, :3]).as_euler("ZYX")[:, 1:] - np.column_stack([pitch, roll]))).max() < 0.1


def test_the_lawnmower_drives_every_alley_of_the_block_end_to_end():
    cfg = scenario_config("orchard-rows")
    world = World(cfg.world, cfg.seed)
    start, yaw, controller = plan(cfg, world)
    plant = SkidSteerPlant(cfg.robot, world.ground, start, yaw)
    log = drive(plant, controller, None)
    alleys = (world.rows_y[:-1] + world.rows_y[1:]) / 2
    x0, x1 = world.row_x_range
    for y in alleys:
        on_alley = np.abs(log.y_m - y) < 0.15
        assert log.x_m[on_alley].min() < x0 - 2 and log.x_m[on_alley].max() > x1 + 2
    assert np.abs(log.wheel_v_mps).max() <= cfg.robot.max_speed_mps + 1e-9


def test_the_ground_truth_map_has_trunks_where_the_world_puts_them():
    from datasets.sim.gt_map import ground_truth_map

    cfg = scenario_config("obstacles")
    world = World(cfg.world, 0)
    grid = ground_truth_map(world, cfg.gt_map)
    trunks = np.array([t["xy"] for t in world.trees])
    rc = grid.world_to_grid(trunks)
    assert np.all(grid.data[rc[:, 0], rc[:, 1]] == 100)
    # Alley centre lines away from obstacles and low branches are free.
    alley = np.column_stack([np.linspace(0, 20, 200), np.full(200, 6.0)])
    rc = grid.world_to_grid(alley)
    assert (grid.data[rc[:, 0], rc[:, 1]] == 0).mean() > 0.9
    # Static obstacles are in the map, the temporary one is not (until asked for).
    box = grid.world_to_grid(np.array([[8.0, 2.0]]))[0]
    cylinder = grid.world_to_grid(np.array([[10.0, 6.2]]))[0]
    assert grid.data[box[0], box[1]] == 100 and grid.data[cylinder[0], cylinder[1]] == 0
    with_temporary = ground_truth_map(world, cfg.gt_map, include_temporary=True)
    assert with_temporary.data[cylinder[0], cylinder[1]] == 100


def test_an_unknown_scenario_is_rejected_by_name():
    with pytest.raises(ConfigError, match="unknown scenario 'vineyard' \\(known: orchard-rows, waypoints, calibration, obstacles\\)"):
        scenario_config("vineyard")


def test_removing_an_obstacle_that_was_never_placed_names_its_id():
    world = World(scenario_config("obstacles").world, 0)
    with pytest.raises(SimError, match="no obstacle with id 42 \\(placed: \\[0, 1, 2\\]\\)"):
        world.remove_obstacle(42)


def test_a_bad_obstacle_kind_is_rejected():
    with pytest.raises(ValueError, match="obstacle kind must be box, cylinder or person, got 'tree'"):
        ObstacleConfig(kind="tree")


def test_wheel_odometry_is_blind_to_slip_and_drifts_by_its_errors():
    from datasets.sim.sensors import odometry_poses

    cfg = scenario_config("orchard-rows")
    world = World(cfg.world, 0)
    start, yaw, controller = plan(cfg, world)
    plant = SkidSteerPlant(cfg.robot, world.ground, start, yaw)
    log = drive(plant, controller, 40.0)  # the first alley, straight
    x, y, heading, v, _ = odometry_poses(log.t_s, log.wheel_v_mps, log.wheel_omega_radps, cfg.odometry,
                                         np.random.default_rng(0), cfg.robot.turn_slip)
    odom_m = np.hypot(x[-1], y[-1])
    true_m = np.hypot(log.x_m[-1] - log.x_m[0], log.y_m[-1] - log.y_m[0])
    ratio = (1 + cfg.odometry.scale_error) / (1 - cfg.robot.longitudinal_slip)
    assert odom_m / true_m == pytest.approx(ratio, abs=0.01)


def test_every_layout_the_bag_writer_knows_is_a_simulator_layout_and_no_other():
    from datasets.record_messages import LIDAR_LAYOUTS
    from datasets.sim.config import LIDAR_LAYOUT_NAMES

    assert set(LIDAR_LAYOUT_NAMES) == set(LIDAR_LAYOUTS)
    LidarConfig(layout="xyzi")
    with pytest.raises(ValueError, match=r"unknown lidar layout 'hesai' \(known: robosense, velodyne, ouster, livox, xyzi\)"):
        LidarConfig(layout="hesai")


@pytest.mark.parametrize("stamp_at", ["start", "end"])
def test_the_2d_scan_from_returns_alone_equals_the_one_from_the_full_sweep(stamp_at):
    from datasets.sim.config import Scan2DConfig
    from datasets.sim.sensors import scan2d_from_points, scan2d_from_sweep

    lidar = LidarModel(LidarConfig(azimuth_step_deg=1.0, stamp_at=stamp_at))
    rng = np.random.default_rng(3)
    index = np.sort(rng.choice(lidar.columns * lidar.beams, 3000, replace=False)).astype(np.int64)
    returns = (index, rng.uniform(0.5, 40.0, index.size), rng.uniform(0, 255, index.size).astype(np.float32))
    times_s = 12.345678912 + lidar.firing_offsets_s()
    T_base_lidar = from_xyz_rpy(0.2, 0.0, 0.6, roll=0.01, pitch=-0.02, yaw=0.03)
    sweep = lidar.scan_moving(times_s, returns, epoch_ns=1_700_000_000_000_000_000)
    stamp_ns = lidar.sweep_stamp_ns(times_s, epoch_ns=1_700_000_000_000_000_000)
    assert stamp_ns == sweep.stamp_ns == sweep.point_stamps_ns[0 if stamp_at == "start" else -1]
    np.testing.assert_array_equal(lidar.points(returns), sweep.points)
    want = scan2d_from_sweep(sweep, T_base_lidar, Scan2DConfig())
    got = scan2d_from_points(lidar.points(returns), stamp_ns, T_base_lidar, Scan2DConfig())
    assert np.isfinite(want.ranges_m).sum() > 100
    np.testing.assert_array_equal(got.ranges_m, want.ranges_m)
    fields = ("stamp_ns", "angle_min_rad", "angle_increment_rad", "range_min_m", "range_max_m", "frame")
    assert [getattr(got, f) for f in fields] == [getattr(want, f) for f in fields]
