"""Compile the odometry's and the localiser's kernels into numba's cache (run by `make setup`), so the
first `orchard-odometry`, `orchard-map` or `orchard-localize` after installation loads them instead of
spending half a minute compiling.

A few synthetic sweeps of a walled yard through `LioOdometry` (LiDAR-inertial from rest, then
LiDAR-only with a dropped stretch of sweeps, which runs the coarse search), and one AMCL warm-up on
a small map: the types the commands pass. A kernel no path here reaches compiles on its first use.

Run: python -m slam.precompile  (prints what it did per kernel: loaded, compiled or not run)
"""

from __future__ import annotations

import json

import numpy as np
from numba.core.registry import CPUDispatcher

from datasets.numba_cache import warm_up

SCAN_PERIOD_NS = 100_000_000


def _yard(rng: np.random.Generator) -> np.ndarray:
    """(N, 3) points on a ground plane, four walls of a 30 m yard and a few posts: enough structure
    for every registration axis."""
    n = 6000
    ground = np.column_stack([rng.uniform(-15, 15, (n, 2)), np.zeros(n)])
    side = rng.uniform(-15, 15, n)
    height = rng.uniform(0.0, 3.0, n)
    wall = rng.integers(0, 4, n)
    walls = np.column_stack([np.where(wall < 2, side, np.where(wall == 2, -15.0, 15.0)),
                             np.where(wall < 2, np.where(wall == 0, -15.0, 15.0), side), height])
    posts = np.repeat(rng.uniform(-12, 12, (12, 2)), 200, axis=0) + rng.normal(0, 0.1, (2400, 2))
    posts = np.column_stack([posts, rng.uniform(0.0, 2.5, 2400)])
    return np.vstack([ground, walls, posts])


def _sweeps(yard: np.ndarray, count: int, speed_mps: float, first: int = 0):
    """LiDAR sweeps (sensor 1 m above the base) driving along +x, one per SCAN_PERIOD_NS."""
    from datasets.records import LidarScan

    for k in range(first, first + count):
        stamp = k * SCAN_PERIOD_NS
        x = speed_mps * stamp * 1e-9
        local = yard - np.array([x, 0.0, 1.0])
        local = local[np.linalg.norm(local[:, :2], axis=1) < 25.0]
        fraction = (np.arctan2(local[:, 1], local[:, 0]) + np.pi) / (2 * np.pi)
        stamps = stamp - SCAN_PERIOD_NS + (fraction * SCAN_PERIOD_NS).astype(np.int64)
        yield LidarScan(int(stamps.max()), local, stamps)


def _imu_between(t0_ns: int, t1_ns: int):
    from datasets.records import ImuSample

    return [ImuSample(int(t), np.zeros(3), np.array([0.0, 0.0, 9.80665]))
            for t in range(t0_ns + 5_000_000, t1_ns + 1, 5_000_000)]


def _odometry() -> None:
    from slam.config import OdometryConfig
    from slam.lio import LioOdometry

    yard = _yard(np.random.default_rng(0))
    T_base_lidar = np.eye(4)
    T_base_lidar[2, 3] = 1.0
    inertial = LioOdometry(OdometryConfig(), T_base_lidar, np.eye(4))
    previous = -SCAN_PERIOD_NS
    for scan in _sweeps(yard, 12, 0.0):  # at rest: the IMU initialises, then the smoother runs
        inertial.step(scan, _imu_between(previous, scan.stamp_ns))
        previous = scan.stamp_ns
    lidar_only = LioOdometry(OdometryConfig(), T_base_lidar)
    for scan in [*_sweeps(yard, 6, 1.0), *_sweeps(yard, 3, 1.0, first=30)]:  # a dropped stretch
        lidar_only.step(scan)


def _localiser() -> None:
    from datasets.records import LaserScan2D, OccupancyGrid
    from slam.odometry_history import OdometryHistory
    from slam.particle_filter import ParticleFilter, beam_scan_from_laser

    data = np.zeros((120, 120), np.int8)
    data[[0, -1], :] = data[:, [0, -1]] = 100
    data[50:60, 70:80] = 100
    pf = ParticleFilter(OccupancyGrid(data, 0.05))
    pf.set_initial_pose(np.array([3.0, 3.0, 0.0]))
    n = 360
    pf.warm_up(beam_scan_from_laser(LaserScan2D(0, -np.pi, 2 * np.pi / n, np.full(n, 2.0), 0.1, 30.0), np.eye(4)))
    odometry = OdometryHistory()  # the odometry's pose at each scan's stamp
    for k, x in enumerate((0.0, 0.1)):
        T = np.eye(4)
        T[0, 3] = x
        odometry.insert(k * SCAN_PERIOD_NS, T)
    odometry.poses_at(np.array([SCAN_PERIOD_NS // 2]))


def kernels() -> dict[str, CPUDispatcher]:
    """Every numba kernel of slam/, by module and name."""
    import importlib

    found = {}
    for name in ("map_index", "deskew", "scan_refinement", "sensor_model", "resampling", "pose_clusters",
                 "histogram_cells", "scan_matcher2d", "odometry_history"):
        module = importlib.import_module(f"slam.{name}")
        found.update({f"{name}.{attr}": value for attr, value in vars(module).items()
                      if isinstance(value, CPUDispatcher)})
    return found


def precompile() -> dict[str, str]:
    return warm_up(kernels(), lambda: (_odometry(), _localiser()))


def main() -> None:
    print(json.dumps(precompile()))


if __name__ == "__main__":
    main()
