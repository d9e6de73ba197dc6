"""Sensor layouts the defaults were not tuned on, end to end on short simulated orchard bags.

A LiDAR on a mast 2.65 m up (the IMU where it was, on the body) sees the canopies from above: the
ground under and beside a canopy is hidden by it, and the map's local ground must not be taken
from the canopy's top. Mapped from the ground-truth poses (a mapping test: the height band alone
is judged), occupied cells within 0.10 m of the simulator's ground-truth map.
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from datasets.map_io import load_map
from mapping.quality import compare_maps
from slam.map_pipeline import MapPipelineConfig, build_map

MATCH_M = 0.10
LIDAR_XYZ_M, IMU_IN_LIDAR_XYZ_M, IMU_IN_LIDAR_RPY_RAD = (0.25, 0.0, 1.15), (-0.12, 0.05, -0.35), (0.0, 0.0, np.pi / 2)


def T_of(xyz, rpy) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.from_euler("xyz", rpy).as_matrix(), xyz
    return T


def mount_lidar(xyz, rpy) -> dict:
    """The simulator's mount with the LiDAR at xyz, rpy in base_link and the IMU left where it is."""
    T_base_imu = T_of(LIDAR_XYZ_M, (0, 0, 0)) @ T_of(IMU_IN_LIDAR_XYZ_M, IMU_IN_LIDAR_RPY_RAD)
    T_lidar_imu = np.linalg.inv(T_of(xyz, rpy)) @ T_base_imu
    return {"lidar_xyz_m": list(xyz), "lidar_rpy_rad": list(rpy), "imu_in_lidar_xyz_m": T_lidar_imu[:3, 3].tolist(),
            "imu_in_lidar_rpy_rad": Rotation.from_matrix(T_lidar_imu[:3, :3]).as_euler("xyz").tolist()}


@pytest.fixture(scope="module")
def mast_map(tmp_path_factory):
    from datasets.sim import cached_run

    run = cached_run("orchard-rows", 12.0, 1, mount=mount_lidar((0.25, 0.0, 2.65), (0.0, 0.0, 0.0)))
    out = tmp_path_factory.mktemp("mast")
    build_map(run / "bag", out, MapPipelineConfig(scan_stride=2), poses=run / "ground_truth.tum")
    return load_map(out / "map.yaml"), load_map(run / "ground_truth_map.yaml")


def test_a_lidar_on_a_mast_maps_the_trunks_not_the_canopy_tops(mast_map):
    grid, truth = mast_map
    quality = compare_maps(grid, truth, MATCH_M)
    assert quality["precision"] >= 0.95, quality  # 0.976
    assert quality["free_accuracy"] >= 0.97, quality  # 0.982
