"""Keyframes of an odometry run: poses spaced by distance and angle, each with a local cloud.

A keyframe's cloud gathers the deskewed scans within `window_m` of travel around it (one 16-beam
sweep is sparse), expressed in the keyframe's base frame, cropped to `max_range_m`, voxel
downsampled and stored as float32: memory stays bounded by keyframes x `max_points`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datasets.errors import DatasetError
from datasets.records import Trajectory
from datasets.transforms import invert, rotation_angle_rad
from slam.errors import SlamError


@dataclass
class KeyframeConfig:
    """Spacing of the keyframes and the content of their local clouds."""

    spacing_m: float = 2.0          # a new keyframe after this much travel...
    spacing_rad: float = 0.5        # ...or this much turning
    window_m: float = 3.0           # scans within +- window_m / 2 of travel build the local cloud
    scan_stride: int = 2            # every n-th scan of the window
    voxel_m: float = 0.15
    max_range_m: float = 40.0       # the fence and the far rows tell alleys apart: keep them
    max_points: int = 30000

    def __post_init__(self):
        if min(self.spacing_m, self.spacing_rad, self.window_m, self.voxel_m, self.max_range_m) <= 0:
            raise ValueError("keyframe spacing, window, voxel and range must be positive")
        if self.scan_stride < 1 or self.max_points < 100:
            raise ValueError("scan_stride must be >= 1 and max_points >= 100")


@dataclass
class Keyframes:
    """stamps_ns (K,), poses (K, 4, 4) T_odom_base from the odometry, travelled_m (K,) along the
    run, clouds : K arrays (Ni, 3) float32 in the keyframe's base frame, session (K,) int."""

    stamps_ns: np.ndarray
    poses: np.ndarray
    travelled_m: np.ndarray
    clouds: list
    session: np.ndarray
    frames: list = field(default_factory=list)   # per session: the odometry frame name

    def __len__(self) -> int:
        return len(self.stamps_ns)

    @staticmethod
    def joined(parts: list["Keyframes"]) -> "Keyframes":
        """One set of several sessions' keyframes, numbered session 0, 1, ... in order."""
        return Keyframes(np.concatenate([p.stamps_ns for p in parts]), np.concatenate([p.poses for p in parts]),
                         np.concatenate([p.travelled_m for p in parts]), [c for p in parts for c in p.clouds],
                         np.concatenate([np.full(len(p), i) for i, p in enumerate(parts)]),
                         [f for p in parts for f in p.frames])


def travelled_m(poses: np.ndarray) -> np.ndarray:
    """(N,) path length from the first pose of (N, 4, 4) poses."""
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def select_keyframes(poses: np.ndarray, spacing_m: float, spacing_rad: float) -> np.ndarray:
    """Indices (K,) into (N, 4, 4) poses: the first, then each pose `spacing_m` of travel or
    `spacing_rad` of rotation past the previous keyframe (a loop over poses, not points)."""
    s = travelled_m(poses)
    keep = [0]
    for i in range(1, len(poses)):
        R = poses[keep[-1], :3, :3].T @ poses[i, :3, :3]
        angle = rotation_angle_rad(R)
        if s[i] - s[keep[-1]] >= spacing_m or angle >= spacing_rad:
            keep.append(i)
    return np.asarray(keep, np.int64)


def lidar_extrinsic(reader, lidar: str, base: str, odometry_config) -> np.ndarray:
    """T_base_lidar (4, 4) resolved as the odometry and the map's grid pass resolve it."""
    from slam.extrinsics import resolve_lidar

    tf = reader.static_transforms()
    for _, scan in reader.records([lidar]):
        oc = odometry_config
        return resolve_lidar(scan.frame, base, None, oc.T_base_lidar, tf, oc.urdf)[1].T_base_sensor
    raise SlamError(f"no LiDAR messages on {lidar}")


def _scan_in_odom(scan, trajectory: Trajectory, T_base_lidar: np.ndarray) -> np.ndarray:
    """The scan's points (N, 3) in the odometry frame, each moved with the trajectory's pose at its stamp."""
    from slam.deskew import deskew

    t = trajectory.stamps_ns
    a = max(int(np.searchsorted(t, scan.point_stamps_ns.min())) - 1, 0)
    b = min(int(np.searchsorted(t, scan.point_stamps_ns.max())) + 1, len(t))
    knots, T_knots = t[a:b], trajectory.poses[a:b]
    body = deskew(scan.points, scan.point_stamps_ns, knots, T_knots, T_knots[-1], T_base_lidar)
    return body @ T_knots[-1, :3, :3].T + T_knots[-1, :3, 3]


def _scans_to(reader, lidar: str, end_ns: int | None):
    """The scans of `lidar` in bag order; with `end_ns`, those stamped up to it, a message that does not
    read once a scan reaching it is read ending the scans (the damage the run stopped at)."""
    reached = end_ns is None
    try:
        for _, scan in reader.records([lidar]):
            if end_ns is not None and scan.stamp_ns > end_ns:
                return
            # the odometry stamps a scan's pose at its last point (or its header stamp, if later)
            last = max(int(scan.point_stamps_ns.max()), int(scan.stamp_ns)) if len(scan) else int(scan.stamp_ns)
            reached = reached or last >= end_ns
            yield scan
    except DatasetError:
        if end_ns is None or not reached:  # damage before the run's last pose: not the part it read
            raise


def build_keyframes(bag: Path, lidar: str, trajectory: Trajectory, T_base_lidar: np.ndarray,
                    config: KeyframeConfig, session: int = 0, end_ns: int | None = None) -> Keyframes:
    """Keyframes of `trajectory` (T_odom_base at scan rate) with their local clouds from `bag`.

    end_ns : the last pose's stamp of a run that a damaged bag stopped: the scans are read up to it,
    and a message past it that does not read ends them as the bag's end would. None: the whole bag."""
    from datasets.bags import BagReader
    from slam.map_index import voxel_subsample

    if len(trajectory) < 2:
        raise SlamError(f"{bag}: too few odometry poses for keyframes ({len(trajectory)})")
    key = select_keyframes(trajectory.poses, config.spacing_m, config.spacing_rad)
    s_all = travelled_m(trajectory.poses)
    s_key = s_all[key]
    T_key_odom = invert(trajectory.poses[key])
    parts: list[list[np.ndarray]] = [[] for _ in key]
    half = config.window_m / 2
    t = trajectory.stamps_ns
    with BagReader(bag) as reader:
        for k, scan in enumerate(_scans_to(reader, lidar, end_ns)):
            if k % config.scan_stride or len(scan) == 0 or not t[0] <= scan.stamp_ns <= t[-1]:
                continue
            s_scan = np.interp(scan.stamp_ns, t, s_all)
            lo, hi = np.searchsorted(s_key, [s_scan - half, s_scan + half], side="left")
            if lo >= hi:
                continue
            points = _scan_in_odom(scan, trajectory, T_base_lidar)
            for j in range(lo, hi):  # the few keyframes whose window holds this scan
                local = points @ T_key_odom[j, :3, :3].T + T_key_odom[j, :3, 3]
                near = np.einsum("ij,ij->i", local[:, :2], local[:, :2]) <= config.max_range_m ** 2
                local = local[near]
                parts[j].append(local[voxel_subsample(local, config.voxel_m)].astype(np.float32))
    clouds = []
    for chunks in parts:
        cloud = np.vstack(chunks) if chunks else np.zeros((0, 3), np.float32)
        cloud = cloud[voxel_subsample(cloud.astype(np.float64), config.voxel_m)] if len(cloud) else cloud
        if len(cloud) > config.max_points:
            cloud = cloud[np.random.default_rng(0).choice(len(cloud), config.max_points, replace=False)]
        clouds.append(np.ascontiguousarray(cloud, np.float32))
    return Keyframes(t[key], trajectory.poses[key], s_key, clouds, np.full(len(key), session), [trajectory.frame])
