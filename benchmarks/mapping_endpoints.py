"""Held-out endpoint score of planar-laser maps: even scans build, odd scans score.

Intel and FR079 (CARMEN logs with their SLAM-corrected poses, matched as `orchard-map LOG --poses
CORRECTED` matches them). A held-out endpoint (a return within the grid's 25 m mapping range)
is explained when an occupied cell lies within one cell of it. The peer is the naive map that
marks every endpoint of the building scans occupied and nothing else. Each remedy for walls that
passing rays erase is scored the same way, and, on planar scans cast in the simulated orchard's
ground-truth map (2 cm / 0.003 rad pose jitter), for free-cell accuracy against that map.

    .venv/bin/python benchmarks/mapping_endpoints.py [--data ../shared/data]
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path

import numpy as np
from scipy import ndimage

REMEDIES = {
    "log-odds only (before)": dict(min_hit_share=1.0),
    "miss -0.1": dict(min_hit_share=1.0, miss_log_odds=-0.1),
    "miss -0.05": dict(min_hit_share=1.0, miss_log_odds=-0.05),
    "Cartographer 0.55 / 0.49": dict(min_hit_share=1.0, hit_log_odds=0.2007, miss_log_odds=-0.0400),
    "endpoint guard 1 cell": dict(min_hit_share=1.0, endpoint_guard_cells=1),
    "endpoint guard 2 cells": dict(min_hit_share=1.0, endpoint_guard_cells=2),
    "grazing 0.5 m": dict(min_hit_share=1.0, grazing_max_m=0.5),
    "guard 1 + grazing 0.5 m": dict(min_hit_share=1.0, endpoint_guard_cells=1, grazing_max_m=0.5),
    "hit share 0.05": dict(min_hit_share=0.05),
    "hit share 0.01": dict(min_hit_share=0.01),
    "hit share 0.003 (default)": {},
    "hit share 0.003, >= 2 hits": dict(min_hits=2),
}


def endpoints_xy(scans, poses, max_range_m: float) -> np.ndarray:
    """(N, 2) world endpoints of the returns within `max_range_m`."""
    rows = []
    for scan, T in zip(scans, poses):  # one vectorised transform per scan
        keep = scan.valid_mask() & (scan.ranges_m <= max_range_m)
        a, r = scan.angles_rad[keep], scan.ranges_m[keep]
        rows.append(np.column_stack([r * np.cos(a), r * np.sin(a)]) @ T[:2, :2].T + T[:2, 3])
    return np.vstack(rows)


def explained_share(grid, xy: np.ndarray) -> float:
    near = ndimage.binary_dilation(grid.data == 100, structure=np.ones((3, 3), bool))
    rc = grid.world_to_grid(xy)
    inside = grid.inside(rc)
    hit = np.zeros(len(rc), bool)
    hit[inside] = near[rc[inside, 0], rc[inside, 1]]
    return float(hit.mean())


def naive_map(xy: np.ndarray, resolution_m: float):
    """Every endpoint's cell occupied, every other cell free."""
    from datasets.records import OccupancyGrid

    rc = np.floor(xy[:, ::-1] / resolution_m).astype(np.int64)
    lo = rc.min(axis=0) - 10
    data = np.zeros(tuple(rc.max(axis=0) + 11 - lo), np.int8)
    data[rc[:, 0] - lo[0], rc[:, 1] - lo[1]] = 100
    return OccupancyGrid(data, resolution_m, (lo[1] * resolution_m, lo[0] * resolution_m))


def build(scans, poses, grid_kwargs: dict):
    from mapping.builder import MapBuilder
    from mapping.config import GridConfig, MappingConfig

    builder = MapBuilder(MappingConfig(grid=GridConfig(**grid_kwargs)), frame="map")
    for scan, T in zip(scans, poses):
        builder.add_laser_scan(scan, T)
    return builder.grid()


def carmen_split(data: Path, raw: str, corrected: str):
    from datasets.carmen import read_carmen
    from datasets.carmen_reference import reference_for_scans

    log = read_carmen(data / "carmen" / raw)
    idx, reference = reference_for_scans(log, data / "carmen" / corrected, body="laser")
    scans, poses = [log.scans[i] for i in idx], reference.poses
    even = np.arange(len(scans)) % 2 == 0
    return ([s for s, e in zip(scans, even) if e], poses[even], [s for s, e in zip(scans, even) if not e],
            poses[~even])


def planar_sim_scans(seed: int = 0):
    """Planar scans (270 deg, 0.5 deg) cast in the simulated orchard's ground-truth map from every
    10th true pose, 1 cm range noise; the poses handed to the map carry 2 cm / 0.003 rad jitter."""
    from datasets.map_io import load_map
    from datasets.records import LaserScan2D
    from datasets.sim import cached_run
    from datasets.trajectory_io import read_tum
    from datasets.transforms import se2

    run = cached_run("orchard-rows", None, 0, world={"rows": 3, "row_length_m": 15.0})
    truth, trajectory = load_map(run / "ground_truth_map.yaml"), read_tum(run / "ground_truth.tum")
    rng = np.random.default_rng(seed)
    angles = np.radians(np.arange(-135.0, 135.0, 0.5))
    steps = np.arange(0.01, 20.0, 0.01)
    occupied = truth.data >= 65
    scans, poses = [], []
    for T in trajectory.poses[::10]:
        yaw = math.atan2(T[1, 0], T[0, 0])
        a = yaw + angles
        xy = T[:2, 3] + steps[None, :, None] * np.stack([np.cos(a), np.sin(a)], -1)[:, None, :]
        rc = truth.world_to_grid(xy.reshape(-1, 2))
        inside = truth.inside(rc)
        hit = np.zeros(len(rc), bool)
        hit[inside] = occupied[rc[inside, 0], rc[inside, 1]]
        hit = hit.reshape(len(a), len(steps))
        ranges = np.where(hit.any(axis=1), steps[hit.argmax(axis=1)], np.inf) + rng.normal(0.0, 0.01, len(a))
        scans.append(LaserScan2D(0, float(angles[0]), math.radians(0.5), ranges, 0.1, 20.0))
        poses.append(se2(T[0, 3] + rng.normal(0, 0.02), T[1, 3] + rng.normal(0, 0.02), yaw + rng.normal(0, 0.003)))
    return scans, np.stack(poses), truth


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("ORCHARD_DATA", "../shared/data")))
    args = parser.parse_args()
    from mapping.config import GridConfig
    from mapping.quality import compare_maps

    logs = {"Intel": ("intel.clf.bz2", "intel-corrected.log.gz"),
            "FR079": ("fr079.clf.bz2", "freiburg-079-corrected.log.gz")}
    splits, naive = {}, {}
    for name, (raw, corrected) in logs.items():
        if not (args.data / "carmen" / raw).exists():
            print(f"{name}: {args.data / 'carmen' / raw} not found, skipped")
            continue
        build_scans, build_poses, held_scans, held_poses = carmen_split(args.data, raw, corrected)
        held_xy = endpoints_xy(held_scans, held_poses, GridConfig().max_range_m)
        splits[name] = (build_scans, build_poses, held_xy)
        naive[name] = explained_share(naive_map(endpoints_xy(build_scans, build_poses, GridConfig().max_range_m),
                                                GridConfig().resolution_m), held_xy)
        print(f"{name}: {len(build_scans)} scans build, {len(held_scans)} score; naive map explains {naive[name]:.4f}")
    sim_scans, sim_poses, truth = planar_sim_scans()
    print(f"\n{'remedy':30s}" + "".join(f" {n:>8s} {'/naive':>7s}" for n in splits) + f" {'sim free':>9s} {'sim prec':>9s}")
    for label, kwargs in REMEDIES.items():
        row = f"{label:30s}"
        for name, (scans, poses, held_xy) in splits.items():
            share = explained_share(build(scans, poses, kwargs), held_xy)
            row += f" {share:8.4f} {share / naive[name]:7.4f}"
        quality = compare_maps(build(sim_scans, sim_poses, kwargs), truth, 0.10)
        print(row + f" {quality['free_accuracy']:9.4f} {quality['precision']:9.4f}", flush=True)
    print("\ncleaned maps (orchard-map's cleanup, with and without the grid's evidence):")
    from mapping.builder import MapBuilder
    from mapping.cleanup import clean_map
    from mapping.config import MappingConfig

    for label, kwargs in (("log-odds only (before)", dict(min_hit_share=1.0)), ("hit share 0.003 (default)", {})):
        row = f"{label:30s}"
        for name, (scans, poses, held_xy) in splits.items():
            builder = MapBuilder(MappingConfig(grid=GridConfig(**kwargs)), frame="map")
            for scan, T in zip(scans, poses):
                builder.add_laser_scan(scan, T)
            grid = builder.grid()
            with_evidence, _ = clean_map(grid, trajectory_xy=poses[:, :2, 3], hits=builder.hit_counts(),
                                         weak=builder.weak_cells())
            without, _ = clean_map(grid, trajectory_xy=poses[:, :2, 3])
            row += f" {name} {explained_share(with_evidence, held_xy):.4f} / {explained_share(without, held_xy):.4f}"
        print(row)
    print("\ntarget: /naive >= 1 on both logs; sim free accuracy as before or better")


if __name__ == "__main__":
    main()
