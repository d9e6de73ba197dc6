"""Simulated runs end to end: the files, the bag through the readers, determinism, the cache, the
closed loop and the command."""

import hashlib
import threading

import numpy as np
import pytest
from typer.testing import CliRunner

from datasets.bags import BagReader
from datasets.errors import DatasetError
from datasets.cli import sim_app
from datasets.map_io import load_map
from datasets.sim import ObstacleConfig, cached_run, scenario_config, simulate
from datasets.sim.closed_loop import ClosedLoopSim
from datasets.sim.mounting import extrinsics
from datasets.trajectory_io import read_tum


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sim") / "run"
    cfg = scenario_config("orchard-rows", duration_s=3.0, seed=4)
    summary = simulate(cfg, out)
    return cfg, out, summary


def test_a_run_writes_every_file_the_design_names(short_run):
    _, out, summary = short_run
    for name in ("bag", "ground_truth.tum", "ground_truth_lidar_link.tum", "ground_truth_imu_link.tum", "world.yaml",
                 "ground_truth_map.yaml", "ground_truth_map.pgm", "overview.png"):
        assert (out / name).exists(), name
    assert summary["lidar_scans"] == 30 and summary["imu_samples"] == 600 and summary["odometry_messages"] == 150


def test_the_bag_reads_back_through_the_readers_with_the_true_extrinsics(short_run):
    cfg, out, _ = short_run
    with BagReader(out / "bag") as bag:
        assert {"/points", "/imu", "/odom", "/scan", "/fix", "/tf_static"} <= set(bag.topics)
        assert bag.topics["/points"].count == 30 and bag.topics["/imu"].count == 600
        assert bag.find_topic("lidar") == "/points" and bag.find_topic("imu") == "/imu"
        tree = bag.static_transforms()
        true = extrinsics(cfg.mount)
        np.testing.assert_allclose(tree.lookup("base_link", "lidar_link"), true["lidar_link"], atol=1e-9)
        np.testing.assert_allclose(tree.lookup("lidar_link", "imu_link"),
                                   np.linalg.inv(true["lidar_link"]) @ true["imu_link"], atol=1e-9)
        scans = [rec for _, rec in bag.records(["/points"])]
        imu = [rec for _, rec in bag.records(["/imu"])]
        odom = [rec for _, rec in bag.records(["/odom"])]
    # Wheel odometry starts at the identity of its frame and stays planar.
    np.testing.assert_allclose(odom[0].T_odom_base, np.eye(4), atol=1e-12)
    assert odom[-1].frame == "odom" and odom[-1].child_frame == "base_link" and odom[-1].T_odom_base[2, 3] == 0.0
    assert odom[-1].T_odom_base[0, 3] > 0.1 and odom[-1].linear_mps[0] > 0.1  # driving off along the alley
    first = scans[0]
    assert len(first) > 10000 and first.frame == "lidar_link" and first.ring.max() == 15
    span_ns = first.point_stamps_ns.max() - first.point_stamps_ns.min()
    assert span_ns == pytest.approx(0.1e9, rel=0.01)
    # At rest (the first 2 s) the IMU reads gravity, rotated into the IMU frame.
    accel = np.array([s.accel for s in imu[:200]])
    assert np.linalg.norm(accel.mean(axis=0)) == pytest.approx(9.80665, abs=0.1)


def test_ground_truth_files_name_their_frame_and_match_the_extrinsics(short_run):
    cfg, out, _ = short_run
    base = read_tum(out / "ground_truth.tum")
    lidar = read_tum(out / "ground_truth_lidar_link.tum")
    assert base.frame == "map" and len(base) == 601
    np.testing.assert_allclose(lidar.poses, base.poses @ extrinsics(cfg.mount)["lidar_link"], atol=1e-8)
    grid = load_map(out / "ground_truth_map.yaml")
    assert grid.resolution_m == pytest.approx(0.05) and (grid.data == 100).any()


def bag_digest(folder):
    with BagReader(folder) as bag:
        h = hashlib.sha256()
        for topic, log_ns, msg in bag.messages(list(bag.topics)):
            h.update(topic.encode() + str(log_ns).encode() + repr(msg).encode())
    return h.hexdigest()


def test_the_same_seed_gives_the_same_bag_and_another_seed_another(tmp_path):
    runs = {}
    for name, seed in (("a", 2), ("b", 2), ("c", 3)):
        simulate(scenario_config("obstacles", duration_s=1.0, seed=seed, bag_format="ros1"), tmp_path / name)
        runs[name] = (tmp_path / name / "orchard.bag").read_bytes()
    assert hashlib.sha256(runs["a"]).digest() == hashlib.sha256(runs["b"]).digest()
    assert runs["a"] != runs["c"]
    assert bag_digest(tmp_path / "a" / "orchard.bag") == bag_digest(tmp_path / "b" / "orchard.bag")


def test_perturbed_static_transforms_differ_from_the_truth_by_the_configured_amount(tmp_path):
    cfg = scenario_config("obstacles", duration_s=0.5, seed=1)
    cfg.tf_static.mode = "perturbed"
    simulate(cfg, tmp_path / "run")
    with BagReader(tmp_path / "run" / "bag") as bag:
        told = bag.static_transforms().lookup("base_link", "lidar_link")
    true = extrinsics(cfg.mount)["lidar_link"]
    assert np.linalg.norm(told[:3, 3] - true[:3, 3]) == pytest.approx(cfg.tf_static.perturb_translation_m, abs=1e-9)
    angle = np.degrees(np.arccos((np.trace(true[:3, :3].T @ told[:3, :3]) - 1) / 2))
    assert angle == pytest.approx(cfg.tf_static.perturb_rotation_deg, abs=1e-6)


def test_cached_run_generates_once_even_when_two_callers_race(tmp_path):
    results = []
    threads = [threading.Thread(target=lambda: results.append(cached_run("obstacles", 0.5, 7, root=tmp_path)))
               for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(results) == 2 and results[0] == results[1]
    assert [p.name for p in tmp_path.iterdir()] == [results[0].name]
    stamp = (results[0] / "summary.json").stat().st_mtime_ns
    assert cached_run("obstacles", 0.5, 7, root=tmp_path) == results[0]
    assert (results[0] / "summary.json").stat().st_mtime_ns == stamp
    other = cached_run("obstacles", 0.5, 7, root=tmp_path, imu={"time_offset_s": 0.01})
    assert other != results[0]


def test_the_driven_simulator_sees_and_hits_a_box_placed_in_the_robots_way():
    sim = ClosedLoopSim(scenario_config("obstacles"), start_xy=(-3.0, 2.0), start_yaw_rad=0.0)
    sim.add_obstacle(ObstacleConfig("box", xy=(2.0, 2.0), size=(0.4, 2.0, 1.0), temporary=True))
    scan = sim.scan2d(noise=False)
    ahead = np.abs(scan.angles_rad) < np.radians(1.0)
    # The box's near face is 4.8 m ahead of base_link (robot at x=-3, face at x=1.8); terrain tilt shifts it by cm.
    assert np.nanmin(scan.ranges_m[ahead]) == pytest.approx(4.8, abs=0.05)
    for _ in range(200):  # drive straight at it until the footprint touches
        state = sim.step(0.6, 0.0, 0.1)
        if sim.footprint_clearance_m(state.x_m, state.y_m, state.yaw_rad) <= 0.0:
            break
    assert sim.footprint_clearance_m(state.x_m, state.y_m, state.yaw_rad) == 0.0
    assert state.x_m + sim.cfg.robot.footprint_length_m / 2 == pytest.approx(1.8, abs=0.15)


def test_the_wheel_odometry_of_the_driven_simulator_runs_at_its_rate_and_drifts_by_its_errors():
    sim = ClosedLoopSim(scenario_config("obstacles"), start_xy=(-3.0, 2.0), start_yaw_rad=0.0)
    first = sim.wheel_odometry()
    np.testing.assert_allclose(first.T_odom_base, np.eye(4))
    for _ in range(50):
        state = sim.step(0.5, 0.0, 0.1)
    odom = sim.wheel_odometry()
    assert odom.stamp_ns == int(round(state.t_s * 1e9)) == 5_000_000_000
    travelled = state.x_m + 3.0
    # The wheels overstate the chassis' travel by the slip and the scale error (2 % and 1.5 %).
    assert odom.T_odom_base[0, 3] / travelled == pytest.approx(1.035, abs=0.01)
    assert odom.linear_mps[0] == pytest.approx(0.5 * 1.015, abs=0.03)


def test_the_command_rejects_an_unknown_scenario_in_one_line(tmp_path):
    result = CliRunner().invoke(sim_app, ["--scenario", "vineyard", "-o", str(tmp_path / "x")])
    assert result.exit_code == 1
    assert result.output.strip() == ("orchard-sim: error: unknown scenario 'vineyard' "
                                     "(known: orchard-rows, waypoints, calibration, obstacles)")


def test_sweeps_in_the_bag_placed_with_the_ground_truth_lie_on_the_worlds_surfaces(short_run):
    import open3d as o3d
    from scipy.spatial.transform import Rotation, Slerp

    from datasets.sim import World

    cfg, out, _ = short_run
    scene, surfaces = World(cfg.world, cfg.seed).scene()
    gt = read_tum(out / "ground_truth_lidar_link.tum")
    slerp = Slerp((gt.stamps_ns - gt.stamps_ns[0]).astype(float), Rotation.from_matrix(np.array(gt.poses[:, :3, :3])))
    with BagReader(out / "bag") as bag:
        scan = [rec for _, rec in bag.records(["/points"])][25]  # 2.5 s in: the robot is driving off
    t = scan.point_stamps_ns - gt.stamps_ns[0]
    position = np.column_stack([np.interp(t, gt.stamps_ns - gt.stamps_ns[0], gt.poses[:, i, 3]) for i in range(3)])
    in_map = slerp(t.astype(float)).apply(np.array(scan.points)) + position
    query = o3d.core.Tensor(in_map.astype(np.float32))
    distance = scene.compute_distance(query).numpy()
    hard = surfaces[scene.compute_closest_points(query)["geometry_ids"].numpy(), 1] == 0  # not foliage
    distance = distance[hard]
    assert hard.mean() > 0.5
    # Range noise is 2 cm (1 sigma) along the beam: 95% of the points lie within about 2 sigma of a surface.
    assert np.percentile(distance, 95) < 0.045
    assert np.median(distance) < 0.015


def test_the_waypoint_tour_halts_at_its_four_stops_for_five_seconds():
    from datasets.sim import SkidSteerPlant, World
    from datasets.sim.scenarios import plan, planned_stops
    from datasets.sim.trajectories import drive

    cfg = scenario_config("waypoints", seed=0)
    world = World(cfg.world, cfg.seed)
    start, yaw, controller = plan(cfg, world)
    stops = np.array(planned_stops(controller))
    log = drive(SkidSteerPlant(cfg.robot, world.ground, start, yaw), controller, None)
    xy = np.column_stack([log.x_m, log.y_m])
    assert stops.shape == (4, 2)
    for stop in stops:
        still = (np.linalg.norm(xy - stop, axis=1) < 0.05) & (np.abs(log.wheel_v_mps) < 1e-3)
        assert np.ptp(log.t_s[still]) == pytest.approx(cfg.trajectory.stop_s, abs=0.05)


@pytest.mark.parametrize("layout", ["velodyne", "ouster"])
def test_other_vendor_layouts_read_back_with_the_same_point_times(tmp_path, layout):
    stamps = {}
    for name in ("robosense", layout):
        cfg = scenario_config("obstacles", duration_s=0.3, seed=5)
        cfg.lidar.layout = name
        cfg.imu.enabled = cfg.odometry.enabled = cfg.gnss.enabled = cfg.scan2d.enabled = False
        simulate(cfg, tmp_path / name)
        with BagReader(tmp_path / name / "bag") as bag:
            stamps[name] = [rec for _, rec in bag.records(["/points"])]
    for a, b in zip(stamps["robosense"], stamps[layout]):
        assert a.stamp_ns == b.stamp_ns
        np.testing.assert_allclose(a.point_stamps_ns, b.point_stamps_ns, atol=1000)  # 1 us
        np.testing.assert_allclose(a.points, b.points, atol=1e-6)


def test_a_cached_run_names_its_own_bag_and_its_config(tmp_path):
    import json

    import yaml

    folder = cached_run("obstacles", 0.3, 2, root=tmp_path, bag_format="ros1")
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["bag"] == str(folder / "orchard.bag")
    with BagReader(folder / "orchard.bag") as bag:  # a ROS 1 bag of 0.3 s: 10 Hz clouds, 200 Hz IMU, 50 Hz odometry
        topics = {name: (info.msgtype, info.count) for name, info in bag.topics.items()}
    assert {name: topics[name] for name in ("/points", "/imu", "/odom")} == {
        "/points": ("sensor_msgs/PointCloud2", 3), "/imu": ("sensor_msgs/Imu", 60), "/odom": ("nav_msgs/Odometry", 15)}
    assert yaml.safe_load((folder / "world.yaml").read_text())["seed"] == 2
    assert yaml.safe_load((folder / "config.yaml").read_text())["bag_format"] == "ros1"


def test_the_true_imu_biases_are_written_beside_the_ground_truth(short_run):
    cfg, out, _ = short_run
    rows = np.loadtxt(out / "ground_truth_imu_biases.csv", delimiter=",", skiprows=1)
    assert rows.shape == (30, 7)
    assert np.all(np.diff(rows[:, 0]) == 100_000_000)
    # Turn-on biases of the configured size, drifting by a random walk over 3 s.
    assert np.abs(rows[:, 1:4]).max() < 5 * cfg.imu.gyro_bias_initial_radps
    assert np.abs(np.diff(rows[:, 4:7], axis=0)).max() < 10 * cfg.imu.accel_bias_random_walk * np.sqrt(0.1)


def test_simulating_into_a_folder_that_has_a_bag_is_refused(tmp_path):
    from datasets.sim.errors import SimError

    (tmp_path / "bag").mkdir()
    with pytest.raises(SimError, match="bag: exists already, not overwriting"):
        simulate(scenario_config("obstacles", duration_s=0.2), tmp_path)


def test_a_removed_temporary_obstacle_leaves_the_scan_and_the_clearance():
    sim = ClosedLoopSim(scenario_config("obstacles"), start_xy=(-3.0, 2.0), start_yaw_rad=0.0)
    oid = sim.add_obstacle(ObstacleConfig("cylinder", xy=(0.0, 2.0), size=(0.3, 0.3, 1.2), temporary=True))
    ahead = lambda scan: np.nanmin(scan.ranges_m[np.abs(scan.angles_rad) < np.radians(1.0)])
    assert ahead(sim.scan2d(noise=False)) == pytest.approx(2.7, abs=0.05)
    assert sim.clearance_m(np.array([[-1.0, 2.0]]))[0] == pytest.approx(0.7, abs=0.06)
    assert (sim.ground_truth_map().data == 100).sum() < (sim.ground_truth_map(include_temporary=True).data == 100).sum()
    sim.remove_obstacle(oid)
    assert ahead(sim.scan2d(noise=False)) > 5.0
    assert sim.clearance_m(np.array([[-1.0, 2.0]]))[0] > 1.5


def test_the_command_applies_a_config_file_and_writes_its_results(tmp_path):
    import json

    import yaml

    config = tmp_path / "sim.yaml"
    config.write_text("tf_static:\n  mode: omit\nimu:\n  time_offset_s: 0.01\n")
    out = tmp_path / "run"
    result = CliRunner().invoke(sim_app, ["--scenario", "obstacles", "--duration", "0.5", "--seed", "3",
                                          "--config", str(config), "-o", str(out), "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output)["imu_samples"] == 100
    with BagReader(out / "bag") as bag:
        assert "/tf_static" not in bag.topics
        first_imu = next(iter(bag.records(["/imu"])))[1]
    assert first_imu.stamp_ns - read_tum(out / "ground_truth.tum").stamps_ns[0] == 10_000_000
    # the results say what was run: the file's settings and the flags
    written = yaml.safe_load((out / "config.yaml").read_text())
    assert (written["scenario"], written["seed"], written["duration_s"]) == ("obstacles", 3, 0.5)
    assert written["tf_static"]["mode"] == "omit" and written["imu"]["time_offset_s"] == 0.01
    assert json.loads((out / "summary.json").read_text())["imu_samples"] == 100


def test_an_unknown_setting_in_the_config_file_is_named(tmp_path):
    config = tmp_path / "sim.yaml"
    config.write_text("imu:\n  rate: 100\n")
    result = CliRunner().invoke(sim_app, ["--config", str(config), "-o", str(tmp_path / "x")])
    assert result.exit_code == 1
    assert result.output.strip() == (
        "orchard-sim: error: unknown setting 'imu.rate' (known: accel_bias_initial_mps2, accel_bias_random_walk, "
        "accel_noise_density, enabled, gravity_mps2, gyro_bias_initial_radps, gyro_bias_random_walk, "
        "gyro_noise_density, noise, rate_hz, time_offset_s)")


class _FailingWriter:
    """Stands in for a BagWriter: fails on the record named 'bad', records what it wrote."""

    def __init__(self):
        self.written, self.closed = [], False

    def write(self, topic, record):
        if record == "bad":
            raise DatasetError(f"cannot write a bad record (topic {topic})")
        self.written.append(record)

    def close(self):
        self.closed = True


def test_an_error_of_the_bag_writer_thread_reaches_the_caller_and_the_bag_is_closed():
    from datasets.sim.bag_thread import ThreadedBagWriter

    fake = _FailingWriter()
    with pytest.raises(DatasetError, match=r"cannot write a bad record \(topic /b\)"):
        with ThreadedBagWriter(lambda: fake) as background:
            background.write_batch([("/a", 1), ("/a", 2)])
            background.write_batch([("/b", "bad"), ("/a", 3)])
    assert fake.written == [1, 2] and fake.closed


def test_a_bag_that_cannot_be_created_is_named_before_anything_is_simulated(tmp_path):
    from datasets.sim.bag_thread import ThreadedBagWriter

    def refuse():
        raise DatasetError(f"{tmp_path}/bag: cannot create bag (read-only)")

    with pytest.raises(DatasetError, match="bag: cannot create bag"):
        with ThreadedBagWriter(refuse):
            pytest.fail("the block must not run when the bag cannot be opened")
