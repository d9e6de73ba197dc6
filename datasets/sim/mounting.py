"""Sensor extrinsics from the config, and what /tf_static says about them."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from datasets.records import StaticTransform
from datasets.sim.config import MountConfig, TfStaticConfig
from datasets.transforms import from_xyz_rpy, make_T


def extrinsics(mount: MountConfig) -> dict[str, np.ndarray]:
    """True T_base_<frame> (4, 4) for lidar_link, imu_link and gnss_link."""
    T_base_lidar = from_xyz_rpy(*mount.lidar_xyz_m, *mount.lidar_rpy_rad)
    T_lidar_imu = from_xyz_rpy(*mount.imu_in_lidar_xyz_m, *mount.imu_in_lidar_rpy_rad)
    return {"lidar_link": T_base_lidar, "imu_link": T_base_lidar @ T_lidar_imu,
            "gnss_link": from_xyz_rpy(*mount.gnss_xyz_m)}


def static_transforms(true: dict[str, np.ndarray], cfg: TfStaticConfig, seed: int) -> list[StaticTransform]:
    """The /tf_static edges base_link -> sensor: true, perturbed (seeded), or none ("omit")."""
    if cfg.mode == "omit":
        return []
    rng = np.random.default_rng([seed, 6])
    out = []
    for frame in sorted(true):
        T = true[frame]
        if cfg.mode == "perturbed":
            axis = rng.normal(size=3)
            rot = Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(cfg.perturb_rotation_deg)).as_matrix()
            shift = rng.normal(size=3)
            T = make_T(T[:3, :3] @ rot, T[:3, 3] + shift / np.linalg.norm(shift) * cfg.perturb_translation_m)
        out.append(StaticTransform("base_link", frame, T))
    return out
