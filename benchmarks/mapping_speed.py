"""Grid-building speed on a 10-minute simulated 16-beam bag, excluding odometry.

The bag is generated once by the simulator into the cache (not stored in the repository). The
ground-truth poses stand in for the odometry, which this benchmark leaves out. Two worker
processes each read, deskew and project one half of the bag (by time) into their own log-odds
grid; the halves are merged. Target: the wall time, bag reading included, at most 1/10 of the bag's
duration on 2 cores.

    .venv/bin/python benchmarks/mapping_speed.py [--duration 600] [--workers 2]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import time

import numpy as np


def build_part(args):
    """One worker: the scans of [start_s, end_s) of the bag into a LogOddsGrid."""
    bag, poses_path, start_s, end_s = args
    from datasets.bags import BagReader
    from datasets.trajectory_io import read_tum
    from mapping.builder import MapBuilder
    from slam.map_pipeline import deskewed_points, poses_at

    cpu0 = time.process_time()
    trajectory = read_tum(poses_path)
    builder = MapBuilder(frame=trajectory.frame)
    read_s = grid_s = 0.0
    points = 0
    with BagReader(bag) as reader:
        lidar = reader.find_topic("lidar")
        T_base_lidar = None
        tf = reader.static_transforms()
        t_read = time.perf_counter()
        for _, scan in reader.records([lidar], start_s=start_s, end_s=end_s):
            t0 = time.perf_counter()
            read_s += t0 - t_read
            if T_base_lidar is None:
                T_base_lidar = tf.lookup("base_link", scan.frame)
            valid, _ = poses_at(trajectory, np.array([scan.stamp_ns]), 500_000_000)
            if valid[0] and len(scan):
                cloud, T_world_lidar, T_world_base = deskewed_points(scan, trajectory, T_base_lidar)
                builder.add_cloud(cloud, T_world_lidar, T_world_base)
                points += len(scan)
            t_read = time.perf_counter()
            grid_s += t_read - t0
    return builder.log_odds, builder.scans, points, read_s, grid_s, time.process_time() - cpu0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=600.0, help="bag length in seconds")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    from datasets.sim import cached_run

    t0 = time.perf_counter()
    run = cached_run("orchard-rows", args.duration, args.seed, world={"rows": 8, "row_length_m": 60.0})
    print(f"bag: {run} ({time.perf_counter() - t0:.1f} s to generate or find)")
    bag, poses = run / "bag", run / "ground_truth.tum"
    from datasets.bags import BagReader

    with BagReader(bag) as reader:
        duration_s = reader.duration_s
    edges = np.linspace(0.0, duration_s + 1e-3, args.workers + 1)
    parts = [(bag, poses, float(a), float(b)) for a, b in zip(edges[:-1], edges[1:])]

    wall0 = time.perf_counter()
    if args.workers == 1:
        results = [build_part(parts[0])]
    else:
        with mp.get_context("fork").Pool(args.workers) as pool:
            results = pool.map(build_part, parts)
    grid = results[0][0]
    for other in results[1:]:
        grid.merge(other[0])
    occupancy = grid.to_occupancy_grid()
    wall_s = time.perf_counter() - wall0

    scans = sum(r[1] for r in results)
    points = sum(r[2] for r in results)
    read_s = sum(r[3] for r in results)
    grid_s = sum(r[4] for r in results)
    print(f"bag duration {duration_s:.1f} s, {scans} scans, {points} points, workers {args.workers}")
    print(f"wall {wall_s:.1f} s = {wall_s / duration_s:.3f} of the bag duration (target <= 0.100)")
    print(f"worker time: bag reading {read_s:.1f} s, deskew + projection + ray casting {grid_s:.1f} s "
          f"({grid_s / max(scans, 1) * 1e3:.1f} ms per scan)")
    cpu = [r[5] for r in results]
    print(f"worker CPU time {' + '.join(f'{c:.1f}' for c in cpu)} s: on {args.workers} otherwise idle cores the "
          f"build would take about {max(cpu):.1f} s = {max(cpu) / duration_s:.3f} of the bag duration")
    print(f"free-space rays {grid.rays_cast} -> {grid.rays_cast / wall_s:,.0f} rays/s; "
          f"endpoints {grid.hits_inserted} -> {grid.hits_inserted / wall_s:,.0f} endpoints/s; "
          f"points {points / wall_s:,.0f} points/s")
    print(f"map {occupancy.shape} cells, {(occupancy.data == 100).sum()} occupied")


if __name__ == "__main__":
    main()
