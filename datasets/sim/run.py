"""Simulate a scenario and write its files: the bag, ground truth per frame, world, map, picture.

Besides the DESIGN.md files, `ground_truth_imu_biases.csv` holds the true IMU biases at 10 Hz
(stamp_ns at the true sample time, gyro rad/s, accel m/s^2, IMU frame).

The work is spread over processes and threads: the caller generates each chunk's records; the
ray-casting processes (`cast_process`: Open3D's casts hold the GIL) cast the LiDAR sweeps ahead of
it, one core each, from the firing poses a thread sends them, and a process of their own measures
the sweeps in order (the sensor model, the 2D scans) and builds the ground-truth map; the bag is
written by a thread of its own (CDR bytes, sqlite releases the GIL), and the ground-truth files by
another. The summary's `generation_cpu_s` is the CPU time of the run (all threads, and the casting
processes once they have ended; `generation_s` is its wall time).
"""

from __future__ import annotations

import resource
import time
from pathlib import Path

import numpy as np
import yaml

from datasets.config import to_dict
from datasets.cores import usable_cores
from datasets.records import ImuSample, Trajectory
from datasets.sim.bag_thread import ThreadedBagWriter
from datasets.sim.cast_process import CastingProcesses
from datasets.sim.config import SimConfig
from datasets.sim.errors import SimError
from datasets.sim.lidar import LidarModel, queue_sweeps
from datasets.sim.robot import SkidSteerPlant
from datasets.sim.world import World

EPOCH_NS = 1_700_000_000_000_000_000  # sim time 0 as a plausible wall-clock stamp (2023-11-14)
CHUNK_S = 1.0
BIAS_RATE_HZ = 10.0  # the true IMU biases, for checking bias estimates (they drift slowly)


def _ns(t_s) -> np.ndarray:
    return EPOCH_NS + np.round(np.asarray(t_s) * 1e9).astype(np.int64)


def _grid_times(t0_s: float, t1_s: float, rate_hz: float) -> np.ndarray:
    """Sample times k / rate in [t0, t1) (integer-indexed, so chunks never drift or overlap)."""
    k0, k1 = int(np.ceil(t0_s * rate_hz - 1e-9)), int(np.ceil(t1_s * rate_hz - 1e-9))
    return np.arange(k0, k1) / rate_hz


def bag_path(cfg: SimConfig, out_dir: Path) -> Path:
    return out_dir / ("orchard.bag" if cfg.bag_format == "ros1" else "bag")


def simulate(cfg: SimConfig, out_dir, progress=None) -> dict:
    """Run the scenario of `cfg` and write the DESIGN.md files into `out_dir`; returns the summary."""
    started, cpu_started = time.perf_counter(), _cpu_s()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    bag = bag_path(cfg, out_dir)
    if bag.exists():
        raise SimError(f"{bag}: exists already, not overwriting")

    # 1. The casting processes start first (their imports overlap the rest of the start): the first
    # builds the ground-truth map and measures the sweeps, the others cast them. Then the world and
    # the motion.
    casters = (2 if usable_cores() >= 2 else 1) if _sweeps_cast(cfg) else 0
    casting = CastingProcesses(cfg.world, cfg.seed, casters)
    try:
        return _simulate(cfg, out_dir, bag, casting, progress, started, cpu_started)
    finally:
        casting.close()


def _sweeps_cast(cfg: SimConfig) -> bool:
    """The LiDAR's sweeps are cast for its PointCloud2 and for the LaserScan sliced from them: a
    robot with a planar laser alone (lidar off, scan2d on) still gets its /scan."""
    return cfg.lidar.enabled or cfg.scan2d.enabled


def _cpu_s() -> float:
    """CPU s of this process (all threads) and of its ended child processes (the casters)."""
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def _simulate(cfg: SimConfig, out_dir: Path, bag: Path, casting: CastingProcesses, progress, started: float,
              cpu_started: float) -> dict:
    # Imported here, after the casting processes have started: scipy's share (splines, rotations)
    # of the start-up then overlaps theirs.
    from concurrent.futures import Future, ThreadPoolExecutor

    from datasets.bag_writer import BagWriter
    from datasets.sim import scenarios
    from datasets.sim.imu import ImuModel
    from datasets.sim.mounting import extrinsics, static_transforms
    from datasets.sim.sensors import gnss_fixes, odometry_poses, odometry_records
    from datasets.sim.trajectories import drive, motion_from_log

    measurer, casters = casting.measurer, casting.casters
    measurer.gt_map(cfg.gt_map)
    world = World(cfg.world, cfg.seed)
    files = ThreadPoolExecutor(max_workers=1, thread_name_prefix="ground-truth")
    start_xy, start_yaw, controller = scenarios.plan(cfg, world)
    stops_xy = scenarios.planned_stops(controller)
    plant = SkidSteerPlant(cfg.robot, world.ground, start_xy, start_yaw, seed=cfg.seed)
    log = drive(plant, controller, cfg.duration_s)
    motion = motion_from_log(log, plant)
    duration_s = float(log.t_s[-1])

    # 2. The LiDAR's sweeps to the casting processes, before the rest is set up: the casts start sooner.
    mounts = extrinsics(cfg.mount)
    lidar = LidarModel(cfg.lidar, cfg.seed)
    sweep_starts = [s for s in _grid_times(0.0, duration_s + 1e-9, cfg.lidar.rate_hz)
                    if s + lidar.period_s <= duration_s + 1e-9] if _sweeps_cast(cfg) else []
    if casters:
        queue_sweeps(casters, cfg.lidar, motion, mounts["lidar_link"], sweep_starts)  # ends their jobs
        scan2d = (mounts["lidar_link"], cfg.scan2d) if cfg.scan2d.enabled else None
        measurer.measure(cfg.lidar, cfg.seed, sweep_starts, EPOCH_NS, scan2d)
    measurer.no_more_jobs()

    # 3. The other sensors.
    imu = ImuModel(cfg.imu, mounts["imu_link"], cfg.seed)
    rng_odom = np.random.default_rng([cfg.seed, 7])
    rng_gnss = np.random.default_rng([cfg.seed, 8])
    ox, oy, oyaw, ov, ow = odometry_poses(log.t_s, log.wheel_v_mps, log.wheel_omega_radps, cfg.odometry, rng_odom,
                                         cfg.robot.turn_slip)
    odom_every = max(1, int(round((1.0 / np.median(np.diff(log.t_s))) / cfg.odometry.rate_hz)))
    odom_index = np.arange(0, log.t_s.size, odom_every)

    # Ground truth, world description, map and picture: in a thread of their own, beside the bag.
    # The map comes first from the measuring process, then the scans: read here, handed over.
    grid = Future()
    ground_truth = files.submit(_write_ground_truth, out_dir, cfg, world, grid.result, motion, mounts, duration_s,
                                (start_xy, start_yaw, stops_xy), ox, oy)

    # 4. The bag, written chunk by chunk in stamp order (bounded memory).
    topics = cfg.topics
    biases: list[np.ndarray] = []
    counts = {"scans": 0, "points": 0, "imu": 0, "odom": 0, "scan2d": 0, "fix": 0}
    kind_of = {topics.imu: "imu", topics.odom: "odom", topics.scan: "scan2d", topics.fix: "fix", topics.points: "scans"}
    try:
        grid.set_result(measurer.result())
        open_bag = BagWriter(bag, fmt=cfg.bag_format, storage=cfg.bag_storage, lidar_layout=cfg.lidar.layout).open
        with ThreadedBagWriter(open_bag, flush_path=bag) as background:
            tf = static_transforms(mounts, cfg.tf_static, cfg.seed)
            if tf:
                background.call(lambda writer: writer.write_static_transforms(tf, EPOCH_NS))
            chunks = int(np.ceil(duration_s / CHUNK_S - 1e-9))
            for c in range(chunks):
                t0, t1 = c * CHUNK_S, min((c + 1) * CHUNK_S, duration_s)  # samples in [0, duration)
                pending: list[tuple[int, int, str, object]] = []
                if cfg.imu.enabled:
                    t = _grid_times(t0, t1, cfg.imu.rate_hz)
                    s = imu.samples(motion, t)
                    stamps = EPOCH_NS + s["stamps_ns"]
                    pending += [(int(st), 0, topics.imu, ImuSample(int(st), g, a)) for st, g, a in zip(stamps, s["gyro"], s["accel"])]
                    every = max(1, int(round(cfg.imu.rate_hz / BIAS_RATE_HZ)))
                    biases.append(np.column_stack([t, s["gyro_bias"], s["accel_bias"]])[::every])
                if _sweeps_cast(cfg):
                    for start in _grid_times(t0, t1, cfg.lidar.rate_hz):
                        if start + lidar.period_s > duration_s + 1e-9:
                            continue
                        sweep = lidar.scan_moving(start + lidar.firing_offsets_s(), measurer.next_returns(), EPOCH_NS)
                        flat = measurer.result() if cfg.scan2d.enabled else None
                        if cfg.lidar.enabled:
                            pending.append((sweep.stamp_ns, 1, topics.points, sweep))
                            counts["points"] += len(sweep)
                        if flat is not None:
                            pending.append((sweep.stamp_ns, 2, topics.scan, flat))
                if cfg.odometry.enabled:
                    idx = odom_index[(log.t_s[odom_index] >= t0) & (log.t_s[odom_index] < t1)]
                    for rec in odometry_records(_ns(log.t_s[idx]), ox[idx], oy[idx], oyaw[idx], ov[idx], ow[idx]):
                        pending.append((rec.stamp_ns, 3, topics.odom, rec))
                if cfg.gnss.enabled:
                    t = _grid_times(t0, t1, cfg.gnss.rate_hz)
                    if t.size:
                        antenna = motion.frame_pose(t, mounts["gnss_link"])[:, :3, 3]
                        for rec in gnss_fixes(_ns(t), antenna, cfg.gnss, rng_gnss):
                            pending.append((rec.stamp_ns, 4, topics.fix, rec))
                pending.sort(key=lambda item: (item[0], item[1]))
                for _, _, topic, _ in pending:
                    counts[kind_of[topic]] += 1
                background.write_batch([(topic, record) for _, _, topic, record in pending])
                if progress is not None:
                    progress(t1, duration_s)
    finally:
        grid.cancel()  # unless read: the files' thread then stops too
        files.shutdown(wait=True)

    # 5. The true IMU biases, collected while writing.
    if biases:
        rows = np.vstack(biases)
        np.savetxt(out_dir / "ground_truth_imu_biases.csv", np.column_stack([_ns(rows[:, 0]), rows[:, 1:]]),
                   fmt=["%d"] + ["%.9f"] * 6, delimiter=",", comments="",
                   header="stamp_ns,gyro_bias_x_radps,gyro_bias_y_radps,gyro_bias_z_radps,"
                          "accel_bias_x_mps2,accel_bias_y_mps2,accel_bias_z_mps2")

    path_length_m = ground_truth.result()
    casting.close()  # ended, so that their CPU time counts
    elapsed = time.perf_counter() - started
    return {
        "scenario": cfg.scenario, "seed": cfg.seed, "duration_s": duration_s,
        "path_length_m": path_length_m,
        "bag": str(bag), "lidar_scans": counts["scans"], "lidar_points": counts["points"],
        "imu_samples": counts["imu"], "odometry_messages": counts["odom"], "scan2d_messages": counts["scan2d"],
        "gnss_fixes": counts["fix"], "trees": len(world.trees), "generation_s": elapsed,
        "real_time_ratio": duration_s / elapsed if elapsed > 0 else float("inf"),
        "generation_cpu_s": _cpu_s() - cpu_started,
    }


def _write_ground_truth(out_dir: Path, cfg: SimConfig, world: World, ground_truth_map, motion, mounts: dict,
                        duration_s: float, start, ox: np.ndarray, oy: np.ndarray) -> float:
    """The ground-truth trajectories (base_link and every sensor frame, at true times on a fixed
    grid), the world description, the ground-truth map (`ground_truth_map()`, asked for last: it is
    built meanwhile) and the overview; returns the path length m."""
    from datasets.map_io import save_map
    from datasets.trajectory_io import write_tum
    from datasets.transforms import from_xyz_rpy

    start_xy, start_yaw, stops_xy = start
    t_gt = _grid_times(0.0, duration_s + 1e-9, cfg.ground_truth_rate_hz)
    T_map_base = motion.pose(t_gt)
    stamps = _ns(t_gt)
    write_tum(out_dir / "ground_truth.tum", Trajectory(stamps, T_map_base, "map", "base_link"))
    for frame in ("lidar_link", "imu_link"):
        write_tum(out_dir / f"ground_truth_{frame}.tum", Trajectory(stamps, T_map_base @ mounts[frame], "map", frame))
    T_map_odom = from_xyz_rpy(start_xy[0], start_xy[1], 0.0, yaw=start_yaw)
    world_doc = {
        "scenario": cfg.scenario, "seed": cfg.seed, "frame": "map", "epoch_ns": EPOCH_NS,
        "start": {"xy_m": list(start_xy), "yaw_rad": start_yaw}, "stops_xy_m": stops_xy,
        "T_map_odom_at_start": T_map_odom.tolist(),
        "extrinsics": {f"T_base_{k}": v.tolist() for k, v in mounts.items()},
        "tf_static": cfg.tf_static.mode,
        "world": world.describe(), "settings": to_dict(cfg.world),
    }
    # libyaml's emitter when there is one: the same text as the pure-Python one, 6x faster
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    (out_dir / "world.yaml").write_text(yaml.dump(world_doc, Dumper=dumper, sort_keys=False))
    grid = ground_truth_map()
    save_map(grid, out_dir / "ground_truth_map.yaml")
    _overview(out_dir / "overview.png", grid, T_map_base, T_map_odom, ox, oy)
    return float(np.linalg.norm(np.diff(T_map_base[:, :2, 3], axis=0), axis=1).sum())


def _overview(path: Path, grid, T_map_base: np.ndarray, T_map_odom: np.ndarray, ox, oy) -> None:
    from datasets.pictures import draw_top_view

    odom = np.column_stack([ox, oy, np.zeros_like(ox), np.ones_like(ox)]) @ T_map_odom.T
    draw_top_view(path, {"ground truth": T_map_base[:, :2, 3], "wheel odometry": odom[:, :2]}, grid=grid)
