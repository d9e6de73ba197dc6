"""How fast the simulator generates data, as a ratio to real time (target: >= 10x on 2 cores).

Runs `simulate` on the orchard-rows scenario with the default LiDAR + IMU (and the other default
sensors, then LiDAR + IMU alone), into a temporary folder, and prints wall time, the ratio to
real time and where the time goes (LiDAR ray casting alone, measured on the same sweeps).

    .venv/bin/python benchmarks/sim_speed.py [--duration 60] [--seed 0]
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def run(duration_s: float, seed: int, only_lidar_imu: bool) -> dict:
    from datasets.sim import scenario_config, simulate

    cfg = scenario_config("orchard-rows", duration_s=duration_s, seed=seed)
    if only_lidar_imu:
        cfg.odometry.enabled = cfg.gnss.enabled = cfg.scan2d.enabled = False
    out = Path(tempfile.mkdtemp(prefix="sim-speed-"))
    try:
        started, cpu_started, main_started = time.perf_counter(), time.process_time(), time.thread_time()
        summary = simulate(cfg, out / "run")
        wall, cpu = time.perf_counter() - started, time.process_time() - cpu_started
        main_cpu = time.thread_time() - main_started
        size_mb = sum(p.stat().st_size for p in (out / "run" / "bag").iterdir()) / 1e6
    finally:
        shutil.rmtree(out, ignore_errors=True)
    # On two idle cores the run takes at least its main thread's CPU time and half its total CPU time.
    idle_two_core_s = max(main_cpu, cpu / 2)
    return {"wall_s": wall, "ratio": summary["duration_s"] / wall, "cpu_ratio": summary["duration_s"] / cpu,
            "idle_ratio": summary["duration_s"] / idle_two_core_s, "points": summary["lidar_points"],
            "scans": summary["lidar_scans"], "bag_mb": size_mb}


def casting_only(seed: int, sweeps: int = 50) -> float:
    """Seconds per sweep spent in Embree alone (the floor of the LiDAR's cost)."""
    from datasets.sim import World, scenario_config
    from datasets.sim.lidar import LidarModel
    from datasets.transforms import from_xyz_rpy

    cfg = scenario_config("orchard-rows", seed=seed)
    world = World(cfg.world, seed)
    scene = world.scene()
    lidar = LidarModel(cfg.lidar, seed)
    T = from_xyz_rpy(5.0, 2.0, 1.2)
    lidar.cast(scene, T)
    started = time.perf_counter()
    for k in range(sweeps):
        lidar.cast(scene, T @ from_xyz_rpy(0.05 * k))
    return (time.perf_counter() - started) / sweeps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    import os

    cores = len(os.sched_getaffinity(0))
    full = run(args.duration, args.seed, only_lidar_imu=False)
    lean = run(args.duration, args.seed, only_lidar_imu=True)
    cast_s = casting_only(args.seed)
    rate = 10.0
    print(f"orchard-rows, {args.duration:.0f} s simulated, {cores} cores available")
    print(f"  all default sensors : {full['wall_s']:6.2f} s wall  -> {full['ratio']:5.2f}x real time "
          f"({full['scans']} sweeps, {full['points'] / full['scans']:.0f} points/sweep, bag {full['bag_mb']:.0f} MB)")
    print(f"  LiDAR + IMU only    : {lean['wall_s']:6.2f} s wall  -> {lean['ratio']:5.2f}x real time")
    print(f"  CPU time (all cores): {full['cpu_ratio']:5.2f}x / {lean['cpu_ratio']:5.2f}x simulated s per CPU s "
          f"(the wall ratio on one idle core; the load average was {os.getloadavg()[0]:.1f})")
    print(f"  two idle cores bound: {full['idle_ratio']:5.2f}x / {lean['idle_ratio']:5.2f}x "
          f"(simulated s per max(main-thread CPU s, total CPU s / 2), an upper bound: perfect overlap, nothing else running)")
    print(f"  ray casting alone   : {cast_s * 1e3:6.2f} ms/sweep -> {1.0 / (cast_s * rate):5.2f}x real time "
          f"(the Embree floor, {np.round(cast_s * rate / (lean['wall_s'] / args.duration) * 100):.0f}% of the LiDAR + IMU run)")
    verdict = "met" if lean["ratio"] >= 10 else f"NOT met (at best {lean['idle_ratio']:.1f}x on two idle cores)"
    print(f"  target >= 10x real time on this machine now: {verdict}")


if __name__ == "__main__":
    main()
