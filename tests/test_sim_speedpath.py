"""The simulator's fast paths give the numbers and bytes of the plain ones, to the bit."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from datasets.bag_writer import BagWriter, _typestore
from datasets.record_messages import LIDAR_LAYOUTS, RecordMessages, cdr_encoders, tf_message_to_cdr
from datasets.records import ImuSample, LidarScan, StaticTransform, WheelOdometry
from datasets.sim import scenario_config
from datasets.sim.config import LidarConfig, RobotConfig
from datasets.sim.cast_process import (CastingProcesses, hits_from_bytes, hits_to_parts, returns_from_bytes,
                                       returns_to_parts)
from datasets.sim.errors import SimError
from datasets.sim.gt_map import ground_truth_map
from datasets.sim.lidar import LidarModel, queue_sweeps
from datasets.sim.mounting import extrinsics
from datasets.sim.robot import SkidSteerPlant
from datasets.sim.scenarios import plan
from datasets.sim.sensors import scan2d_from_sweep
from datasets.sim.trajectories import drive, motion_from_log
from datasets.sim.world import World

MSGTYPES = {ImuSample: "sensor_msgs/msg/Imu", WheelOdometry: "nav_msgs/msg/Odometry",
            LidarScan: "sensor_msgs/msg/PointCloud2"}


def _records(rng, i: int):
    stamp = int(rng.integers(0, 2 ** 31 * 10 ** 9))
    frame = "x" * int(rng.integers(1, 12))
    yield ImuSample(stamp, rng.normal(size=3) * 10.0 ** rng.integers(-5, 5), rng.normal(size=3), frame)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=i).as_matrix()
    T[:3, 3] = rng.normal(size=3) * 100
    yield WheelOdometry(stamp, T, rng.normal(size=3), rng.normal(size=3), frame, "c" * int(rng.integers(1, 14)))
    n = int(rng.integers(0, 300))
    points = rng.normal(size=(n, 3)) * 20
    if i % 7 == 0 and n:
        points[0, 1] = np.nan
    yield LidarScan(stamp, points, stamp + np.sort(rng.integers(0, 10 ** 8, n)), frame, True,
                    (rng.random(n) * 255).astype(np.float32) if i % 5 else None,
                    rng.integers(0, 16, n).astype(np.uint16) if i % 4 else None)


@pytest.mark.parametrize("layout", sorted(LIDAR_LAYOUTS))
def test_the_direct_cdr_bytes_equal_rosbags_serialisation_of_the_built_messages(layout):
    store = _typestore("ros2")
    messages, encoders = RecordMessages(store, False, layout), cdr_encoders(layout)
    builders = {ImuSample: messages.imu, WheelOdometry: messages.odometry, LidarScan: messages.pointcloud}
    rng = np.random.default_rng(3)
    compared = 0
    for i in range(60):
        for record in _records(rng, i):
            expected = bytes(store.serialize_cdr(builders[type(record)](record), MSGTYPES[type(record)]))
            assert encoders[type(record)](record) == expected
            compared += 1
    assert compared == 180


def test_the_direct_tf_message_bytes_equal_rosbags_serialisation():
    store = _typestore("ros2")
    messages = RecordMessages(store, False, "robosense")
    rng = np.random.default_rng(5)
    for n in range(5):
        for _ in range(20):
            transforms = [StaticTransform("p" * int(rng.integers(0, 9)), "c" * int(rng.integers(0, 12)),
                                          _random_transform(rng)) for _ in range(n)]
            stamp = int(rng.integers(0, 2 ** 31 * 10 ** 9))
            expected = bytes(store.serialize_cdr(messages.tf(transforms, stamp), "tf2_msgs/msg/TFMessage"))
            assert tf_message_to_cdr(transforms, stamp) == expected


def _random_transform(rng) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    T[:3, 3] = rng.normal(size=3)
    return T


def _connections(bag):
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        return sorted((c.topic, c.msgtype, c.msgdef.data, c.digest) for c in reader.connections)


def test_ros2_bags_take_the_typestore_s_definitions_from_the_cache_file_without_building_it(tmp_path, monkeypatch):
    monkeypatch.setenv("ORCHARD_CACHE", str(tmp_path / "cache"))
    store = _typestore("ros2")
    rng = np.random.default_rng(2)
    records = list(_records(rng, 1))
    tf = [StaticTransform("base_link", "lidar_link", _random_transform(rng))]
    opened = []
    for name in ("cold", "warm"):
        with BagWriter(tmp_path / name) as writer:
            writer.write_static_transforms(tf, 5)
            for topic, record in zip(("/imu", "/odom", "/points"), records):
                writer.write(topic, record)
            opened.append(writer._store)
    assert opened[0] is not None and opened[1] is None  # generated once, then read back
    expected = sorted((topic, msgtype, store.generate_msgdef(msgtype, ros_version=2)[0], store.hash_rihs01(msgtype))
                      for topic, msgtype in (("/tf_static", "tf2_msgs/msg/TFMessage"), ("/imu", "sensor_msgs/msg/Imu"),
                                             ("/odom", "nav_msgs/msg/Odometry"),
                                             ("/points", "sensor_msgs/msg/PointCloud2")))
    assert _connections(tmp_path / "cold") == _connections(tmp_path / "warm") == expected


def _reference_step(plant, v_cmd, omega_cmd, dt):
    """The plant's step written on its attributes with min/max, as the substeps read before."""
    r = plant.robot
    v_cmd = min(max(float(v_cmd), -r.max_speed_mps), r.max_speed_mps)
    omega_cmd = min(max(float(omega_cmd), -r.max_yaw_rate_radps), r.max_yaw_rate_radps)
    decay = math.exp(-dt / 2.0)
    plant._slip_noise = plant._slip_noise * decay + r.slip_noise * math.sqrt(1 - decay ** 2) * plant._rng.normal(size=2)
    long_slip = r.longitudinal_slip * (1 + plant._slip_noise[0] / max(r.longitudinal_slip, 1e-9) * 0.5)
    turn_slip = min(max(r.turn_slip + plant._slip_noise[1], 0.0), 0.9)
    creep_gain = r.lateral_slip_per_slope * plant._cross_slope()
    n = max(1, int(round(dt / plant._substep_s)))
    h = dt / n
    tau = r.wheel_time_constant_s
    for _ in range(n):
        dv = (v_cmd - plant.wheel_v) / tau
        limit_v = r.max_accel_mps2 if dv * plant.wheel_v >= 0 else r.max_decel_mps2
        plant.wheel_v += min(max(dv, -limit_v), limit_v) * h
        dw = (omega_cmd - plant.wheel_omega) / tau
        plant.wheel_omega += min(max(dw, -r.max_yaw_accel_radps2), r.max_yaw_accel_radps2) * h
        plant.v = plant.wheel_v * (1 - long_slip)
        plant.omega = plant.wheel_omega * (1 - turn_slip)
        lateral = -creep_gain * abs(plant.v)
        yaw_mid = plant.yaw_rad + 0.5 * plant.omega * h
        c, s = math.cos(yaw_mid), math.sin(yaw_mid)
        plant.x_m += (c * plant.v - s * lateral) * h
        plant.y_m += (s * plant.v + c * lateral) * h
        plant.yaw_rad += plant.omega * h
    plant.t_s += n * h


def test_the_plant_steps_on_local_floats_give_the_attribute_version_s_numbers():
    cfg = scenario_config("calibration", seed=2)
    world = World(cfg.world, cfg.seed)
    robot = RobotConfig(lateral_slip_per_slope=0.3)
    fast = SkidSteerPlant(robot, world.ground, (6.0, -5.0), 0.3, seed=5)
    reference = SkidSteerPlant(robot, world.ground, (6.0, -5.0), 0.3, seed=5)
    rng = np.random.default_rng(8)
    for _ in range(1500):  # commands past the limits both ways, holds of 1..30 ms
        v, omega, dt = rng.uniform(-2, 2), rng.uniform(-3, 3), float(rng.integers(1, 31)) / 1000
        fast.step(v, omega, dt)
        _reference_step(reference, v, omega, dt)
        assert (fast.x_m, fast.y_m, fast.yaw_rad, fast.wheel_v, fast.wheel_omega, fast.v, fast.omega, fast.t_s) == \
            (reference.x_m, reference.y_m, reference.yaw_rad, reference.wheel_v, reference.wheel_omega,
             reference.v, reference.omega, reference.t_s)


def _world_and_motion(cfg):
    world = World(cfg.world, cfg.seed)
    start_xy, start_yaw, controller = plan(cfg, world)
    plant = SkidSteerPlant(cfg.robot, world.ground, start_xy, start_yaw, seed=cfg.seed)
    return world, motion_from_log(drive(plant, controller, cfg.duration_s), plant)


def test_sweeps_cast_by_two_processes_and_measured_in_order_equal_one_by_one_sweeps_here():
    cfg = scenario_config("orchard-rows", duration_s=4.0, seed=6)
    world, motion = _world_and_motion(cfg)
    T_base_lidar = extrinsics(cfg.mount)["lidar_link"]
    lidar_cfg = LidarConfig(azimuth_step_deg=1.0)
    scene, starts = world.scene(), np.arange(30) / 10.0
    one_by_one = LidarModel(lidar_cfg, seed=4)
    expected = [one_by_one.measure_moving(*one_by_one.cast_moving(scene, motion, T_base_lidar, s), epoch_ns=7)
                for s in starts]
    casting = CastingProcesses(cfg.world, cfg.seed, 2)
    try:
        measurer = casting.measurer
        measurer.gt_map(cfg.gt_map)
        queue_sweeps(casting.casters, lidar_cfg, motion, T_base_lidar, starts)
        measurer.measure(lidar_cfg, 4, starts, 7, (T_base_lidar, cfg.scan2d))
        measurer.no_more_jobs()
        grid = measurer.result()
        scans = LidarModel(lidar_cfg)  # the measuring process's returns made into scans here
        got = [(scans.scan_moving(s + scans.firing_offsets_s(), measurer.next_returns(), 7), measurer.result())
               for s in starts]
    finally:
        casting.close()
    for (scan, flat), want in zip(got, expected):
        assert len(want) > 0 and (scan.stamp_ns, scan.frame, scan.deskewable) == (want.stamp_ns, want.frame, True)
        for name in ("points", "point_stamps_ns", "intensity", "ring"):
            assert getattr(scan, name).dtype == getattr(want, name).dtype
            assert np.array_equal(getattr(scan, name), getattr(want, name))
        flat_here = scan2d_from_sweep(want, T_base_lidar, cfg.scan2d)
        assert np.array_equal(flat.ranges_m, flat_here.ranges_m)
        assert (flat.stamp_ns, flat.angle_min_rad, flat.frame) == (flat_here.stamp_ns, flat_here.angle_min_rad,
                                                                    flat_here.frame)
    here = ground_truth_map(world, cfg.gt_map)
    assert np.array_equal(grid.data, here.data) and (grid.resolution_m, grid.origin_xy) == (here.resolution_m, here.origin_xy)


def test_closing_the_casting_processes_while_poses_wait_on_full_pipes_ends_them_and_the_sender():
    cfg = scenario_config("orchard-rows", duration_s=4.0, seed=6)
    _, motion = _world_and_motion(cfg)
    starts = np.arange(100) / 10.0  # 8.6 MB of poses, 38 MB of hits, 29 MB of returns: far more than the pipes hold
    casting = CastingProcesses(cfg.world, cfg.seed, 2)
    try:
        sender = queue_sweeps(casting.casters, LidarConfig(), motion, extrinsics(cfg.mount)["lidar_link"], starts)
        casting.measurer.measure(LidarConfig(), 0, starts, 0)
        casting.measurer.next_returns()
        assert sender.is_alive()  # blocked on a full pipe
    finally:
        casting.close()
    sender.join(timeout=30.0)
    assert not sender.is_alive()
    assert casting._process.returncode is not None


def test_hits_cross_the_pipe_unchanged():
    rng = np.random.default_rng(3)
    n = 1000
    cast = (np.sort(rng.choice(28800, n, replace=False)).astype(np.int64),
            (rng.random(n) * 100).astype(np.float32).astype(np.float64),
            rng.random((n, 2)).astype(np.float32), rng.random(n).astype(np.float32))
    back = hits_from_bytes(b"".join(bytes(part) for part in hits_to_parts(cast)))
    for a, b in zip(cast, back):
        assert a.dtype == b.dtype and np.array_equal(a, b)


def test_returns_cross_the_pipe_unchanged():
    rng = np.random.default_rng(4)
    n = 1000
    returns = (np.sort(rng.choice(28800, n, replace=False)).astype(np.int64), rng.random(n) * 100,
               (rng.random(n) * 255).astype(np.float32))
    back = returns_from_bytes(b"".join(bytes(part) for part in returns_to_parts(returns)))
    for a, b in zip(returns, back):
        assert np.array_equal(a, b)
    assert (back[1].dtype, back[2].dtype) == (np.float64, np.float32)


def test_a_casting_process_that_fails_is_an_error_of_the_caller_and_ends_all_of_them():
    cfg = scenario_config("orchard-rows", duration_s=4.0, seed=6)
    casting = CastingProcesses(cfg.world, cfg.seed, 1)
    try:
        casting.measurer.gt_map("not a GtMapConfig")  # fails inside the measuring process
        with pytest.raises(SimError, match="ray-casting process ended early"):
            casting.measurer.result()
    finally:
        casting.close()
    assert casting._process.returncode is not None


def test_a_caster_that_fails_is_an_error_of_the_caller_and_ends_all_of_them():
    cfg = scenario_config("orchard-rows", duration_s=4.0, seed=6)
    casting = CastingProcesses(cfg.world, cfg.seed, 1)
    try:
        casting.casters[0].sweeps("not a LidarConfig", 1)  # fails inside the caster
        casting.measurer.measure(LidarConfig(), 0, [0.0], 0)
        with pytest.raises(SimError, match="ray-casting process ended early"):
            casting.measurer.next_returns()
    finally:
        casting.close()
    assert casting._process.returncode is not None


def test_flushing_the_bag_to_disk_as_it_grows_leaves_its_files_as_they_are(tmp_path):
    from datasets.sim.bag_thread import flush_to_disk

    (tmp_path / "bag" / "sub").mkdir(parents=True)
    files = {tmp_path / "bag" / "bag.db3": b"x" * 5000, tmp_path / "bag" / "sub" / "a": b"y", tmp_path / "one.bag": b"z" * 7}
    for path, data in files.items():
        path.write_bytes(data)
    flush_to_disk(tmp_path / "bag")
    flush_to_disk(tmp_path / "one.bag")
    assert all(path.read_bytes() == data for path, data in files.items())


def test_ros2_sqlite_bags_are_written_in_16_kib_pages_and_read_back_as_written(tmp_path):
    import sqlite3

    from rosbags.rosbag2 import Reader

    from datasets.bag_writer import SQLITE_PAGE_BYTES

    rng = np.random.default_rng(5)
    records = [rec for i in range(30) for rec in _records(rng, i)]
    with BagWriter(tmp_path / "bag") as bag:
        for rec in records:
            bag.write("/" + type(rec).__name__, rec)
    connection = sqlite3.connect(tmp_path / "bag" / "bag.db3")
    try:
        assert connection.execute("PRAGMA page_size").fetchone()[0] == SQLITE_PAGE_BYTES == 16384
        assert connection.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        connection.close()
    encoders = cdr_encoders("robosense")
    with Reader(tmp_path / "bag") as reader:
        read = [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]
    assert sorted(read) == sorted(("/" + type(rec).__name__, rec.stamp_ns, encoders[type(rec)](rec)) for rec in records)


def _plain_bumps(ground, x, y):
    """The bumps' sum as one expression over every neighbour slot, the table's padding included."""
    cx, cy = ground._cell_of(x, y)
    rows = ground._table_rows.reshape(ground._cells[0] + 2, ground._cells[1] + 2, -1)
    near = rows[cx[:, None] + 1 + np.array([-1, -1, -1, 0, 0, 0, 1, 1, 1]),
                cy[:, None] + 1 + np.array([-1, 0, 1, -1, 0, 1, -1, 0, 1])].reshape(x.size, -1)
    d2 = (x[:, None] - ground._bump_x[near]) ** 2 + (y[:, None] - ground._bump_y[near]) ** 2
    u = np.clip(1.0 - d2 / ground._bump_support2[near], 0.0, None)
    return (u ** 3 * ground._bump_h[near]).sum(axis=1)


@pytest.mark.parametrize("scenario,seed", [("orchard-rows", 11), ("obstacles", 3)])
def test_the_bumps_summed_over_real_neighbours_equal_the_plain_expression_to_the_bit(scenario, seed):
    ground = World(scenario_config(scenario, None, duration_s=10, seed=seed).world, seed).ground
    x0, y0, x1, y1 = ground.bounds_xy
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(x0 - 3, x1 + 3, 20000), rng.uniform(y0 - 3, y1 + 3, 20000)
    fast, plain = ground._bumps(x, y), _plain_bumps(ground, x, y)
    assert np.count_nonzero(plain) > 1000
    assert np.array_equal(fast.view(np.int64), plain.view(np.int64))
