"""Grid-building speed of `orchard-map` on a simulated 16-beam bag, odometry excluded.

The bag (an 8-row, 60 m orchard block, RS-16 at 10 Hz, 269 s like the held-out bag of issue 13)
is generated once by the simulator into the cache; its ground-truth poses stand in for the
odometry. Three runs over the same bag, one after the other:

1. the single-process pass with the CPU time of each stage (decode, deskew, height band,
   virtual scan, ray casting, grid update);
2. the pass `orchard-map` runs (`slam.lidar_grid.grid_pass`: this process and one worker);
3. the previous implementation (OpenCV-drawn ray casting, `project_scan`, einsum deskew), the
   baseline the ratios are taken against (`--no-baseline` skips it).

Target: the grid in at most 1/30 of the recording. On a shared machine wall times mean little:
the figures that count are CPU times, and for the two-process pass its critical path (the
larger of the two processes' CPU times), which is its wall time on two otherwise idle cores.

    .venv/bin/python benchmarks/mapping_speed.py [--duration 269] [--no-baseline]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

TARGET = 1.0 / 30.0


def staged_pass(bag, trajectory, T_base_lidar):
    """The single-process pass with CPU seconds per stage -> (stages, scans, grid)."""
    import mapping.builder as builder_module
    import mapping.beams as beams
    import slam.map_pipeline as map_pipeline
    from mapping.builder import MapBuilder
    from mapping.grid import LogOddsGrid
    from slam.lidar_grid import grid_pass

    stages: dict[str, float] = {}
    patched = []

    def timed(owner, name, key):
        original = getattr(owner, name)

        def wrapper(*args, **kwargs):
            t0 = time.process_time()
            try:
                return original(*args, **kwargs)
            finally:
                stages[key] = stages.get(key, 0.0) + time.process_time() - t0

        setattr(owner, name, wrapper)
        patched.append((owner, name, original))

    timed(map_pipeline, "deskewed_points", "deskew")
    timed(beams, "in_range_heights", "height band")
    timed(builder_module, "project_scan_fast", "projection")
    timed(builder_module, "rasterise", "ray casting (rasterise)")
    timed(MapBuilder, "observe_cloud", "observation")
    timed(LogOddsGrid, "apply_footprint", "grid update")
    try:
        builder = MapBuilder(frame=trajectory.frame)
        cpu0 = time.process_time()
        done = grid_pass(bag, "/points", trajectory, T_base_lidar, builder, 0.5, False, workers=1)
        total = time.process_time() - cpu0
    finally:
        for owner, name, original in patched:
            setattr(owner, name, original)
    stages["virtual scan"] = stages.pop("projection") - stages["height band"]
    stages["observation checks"] = stages.pop("observation") - stages["virtual scan"] - \
        stages["height band"] - stages["ray casting (rasterise)"]
    stages["bag reading + decoding + rest"] = total - sum(stages.values())
    return stages, len(done.scans), builder.log_odds


def baseline_pass(bag, trajectory, T_base_lidar):
    """The previous implementation, one process -> (CPU s, grid)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from test_grid_speedpath import ReferenceGrid, reference_integrate

    from datasets.bags import BagReader
    from mapping.config import MappingConfig
    from mapping.projection import project_scan
    from slam.deskew import poses_at_ns

    cfg = MappingConfig()
    grid = ReferenceGrid(cfg.grid)
    cpu0 = time.process_time()
    with BagReader(bag) as reader:
        for _, scan in reader.records(["/points"]):
            t = scan.point_stamps_ns
            lo, hi = int(t.min()), int(t.max())
            knots = np.linspace(lo, hi, 16).astype(np.int64)
            T_world_base = poses_at_ns(trajectory.stamps_ns, trajectory.poses, np.append(knots, scan.stamp_ns))
            T_world_lidar = T_world_base @ T_base_lidar
            which = np.minimum(np.round((t - lo) / max(hi - lo, 1) * 15).astype(np.int64), 15)
            points = np.einsum("nij,nj->ni", T_world_lidar[which, :3, :3], scan.points) + T_world_lidar[which, :3, 3]
            p = project_scan(points, T_world_lidar[-1, :3, 3], T_world_base[-1, :3, 3], cfg.projection, cfg.grid)
            reference_integrate(grid, p.sensor_xy, p.angles_rad, p.free_ranges_m, p.obstacles_xy,
                                cfg.projection.miss_log_odds)
    return time.process_time() - cpu0, grid


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=269.0, help="bag length in seconds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-baseline", action="store_true", help="skip the previous implementation")
    args = parser.parse_args()

    from datasets.bags import BagReader
    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum
    from mapping.builder import MapBuilder
    from slam.config import OdometryConfig
    from slam.lidar_grid import grid_pass, lidar_extrinsics

    t0 = time.perf_counter()
    run = cached_run("orchard-rows", args.duration, args.seed, world={"rows": 8, "row_length_m": 60.0})
    print(f"bag: {run} ({time.perf_counter() - t0:.1f} s to generate or find)")
    bag, trajectory = run / "bag", read_tum(run / "ground_truth.tum")
    with BagReader(bag) as reader:
        duration_s, n_msgs = reader.duration_s, reader.topics["/points"].count
    T_base_lidar, _ = lidar_extrinsics(bag, "/points", "base_link", OdometryConfig())

    # 1. Stages, one process.
    stages, scans, grid = staged_pass(bag, trajectory, T_base_lidar)
    serial_s = sum(stages.values())
    print(f"recording {duration_s:.1f} s, {scans} of {n_msgs} scans mapped, {grid.rays_cast:,} rays, "
          f"{grid.hits_inserted:,} hits")
    print("one process, CPU time per stage:")
    for name, seconds in sorted(stages.items(), key=lambda kv: -kv[1]):
        print(f"  {name:32s} {seconds:7.2f} s  {seconds / scans * 1e3:6.2f} ms/scan  {seconds / serial_s:5.1%}")
    print(f"  {'total':32s} {serial_s:7.2f} s  = {serial_s / duration_s:.4f} of the recording")

    # 2. The pass orchard-map runs.
    builder = MapBuilder(frame=trajectory.frame)
    done = grid_pass(bag, "/points", trajectory, T_base_lidar, builder, 0.5, False)
    critical_s = max(done.main_cpu_s, done.worker_cpu_s)
    print(f"orchard-map's pass ({done.workers} processes): CPU {done.main_cpu_s:.2f} s here + "
          f"{done.worker_cpu_s:.2f} s in the worker; critical path {critical_s:.2f} s = "
          f"{critical_s / duration_s:.4f} of the recording (target <= {TARGET:.4f}: "
          f"{'met' if critical_s / duration_s <= TARGET else 'not met'}); wall {done.wall_s:.2f} s = "
          f"{done.wall_s / duration_s:.4f} on this machine as loaded now")
    window = (grid.offset_rc, grid.log_odds.shape)  # the one-process grid's tiles
    same = all(np.array_equal(a, b) for a, b in zip(builder.log_odds.cells(*window), grid.cells(*window)))
    print(f"  its grid equals the one-process grid cell for cell: {same}")

    # 3. The previous implementation.
    if not args.no_baseline:
        baseline_s, reference = baseline_pass(bag, trajectory, T_base_lidar)
        from test_grid_speedpath import same_cells  # on the path since baseline_pass

        same = same_cells(grid, reference)
        print(f"previous implementation, one process: CPU {baseline_s:.2f} s = {baseline_s / duration_s:.4f} of the "
              f"recording; ratios: one process {baseline_s / serial_s:.2f}x, two processes (critical path) "
              f"{baseline_s / critical_s:.2f}x; same cells: {same}")


if __name__ == "__main__":
    main()
