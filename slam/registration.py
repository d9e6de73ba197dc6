"""Scan-to-map registration on KISS-ICP's voxel map, and the information it carries.

KISS-ICP returns only the pose. At convergence we find the correspondences of a subsample of the
scan in a KD-tree of the (voxel-thinned) map that is rebuilt only every few scans, and build the
point-to-plane Gauss-Newton Hessian with KISS-ICP's robust weights. Its inverse is the factor's
covariance: directions the geometry does not observe (along a row of trunks) stay weak.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.config import IcpConfig, ScanConfig


@dataclass(frozen=True)
class Registration:
    """T_world_body (4, 4); information (6, 6) in GTSAM's Pose3 tangent order (rotation, translation)."""

    T_world_body: np.ndarray
    information: np.ndarray
    correspondences: int
    eigenvalues: np.ndarray      # (6,) of the Hessian, ascending
    translation_ratio: float     # smallest / largest eigenvalue of the translation block
    degenerate: bool
    threshold_m: float


class ScanMatcher:
    """KISS-ICP voxel map + adaptive threshold + robust registration, with an information estimate."""

    def __init__(self, scan: ScanConfig, icp: IcpConfig):
        from kiss_icp.pybind import kiss_icp_pybind as kp

        self._kp = kp
        self.scan, self.icp = scan, icp
        self._map = kp._VoxelHashMap(voxel_size=scan.map_voxel_m, max_distance=scan.max_range_m,
                                     max_points_per_voxel=scan.max_points_per_voxel)
        self._registration = kp._Registration(max_num_iterations=icp.max_iterations,
                                              convergence_criterion=icp.convergence, max_num_threads=icp.threads)
        self._threshold = kp._AdaptiveThreshold(initial_threshold=icp.initial_threshold_m,
                                                min_motion_th=icp.min_motion_m, max_range=scan.max_range_m)
        self._index = None
        self._normals = None
        self._map_points = None
        self._since_refresh = 0
        self._rng = np.random.default_rng(0)

    @property
    def empty(self) -> bool:
        return self._map._empty()

    def voxelize(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(N, 3) -> (source points to register, points to insert into the map)."""
        vec = self._kp._Vector3dVector
        if not points.flags.writeable:
            points = points.copy()
        insert = np.asarray(self._kp._voxel_down_sample(vec(points), self.scan.insert_voxel_m))
        source = np.asarray(self._kp._voxel_down_sample(vec(insert), self.scan.source_voxel_m))
        return source, insert

    def register(self, source: np.ndarray, T_guess: np.ndarray) -> Registration:
        """Align `source` (N, 3, body frame) to the map starting from `T_guess` (4, 4)."""
        sigma = float(self._threshold._compute_threshold())
        T = np.asarray(self._registration._align_points_to_map(
            points=self._kp._Vector3dVector(source), voxel_map=self._map, initial_guess=T_guess,
            max_correspondance_distance=3.0 * sigma, kernel=sigma))
        self._threshold._update_model_deviation(model_deviation=np.linalg.inv(T_guess) @ T)
        return self._information(source, T, sigma)

    def update_map(self, insert: np.ndarray, T_world_body: np.ndarray) -> None:
        self._map._update(self._kp._Vector3dVector(insert), T_world_body)
        self._since_refresh += 1

    def reset_map(self, points_world: np.ndarray) -> None:
        """Replace the map's content (e.g. after re-levelling the odometry frame)."""
        self._map._clear()
        self._map._add_points(self._kp._Vector3dVector(points_world))
        self._index = None

    def map_points(self) -> np.ndarray:
        """(M, 3) world points of the local map."""
        return np.asarray(self._map._point_cloud())

    def _refresh_index(self) -> None:
        import open3d as o3d
        from scipy.spatial import cKDTree

        pts = np.asarray(self._kp._voxel_down_sample(self._map._point_cloud(), self.scan.insert_voxel_m))
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(self.icp.normal_neighbours))
        self._map_points, self._normals = pts, np.asarray(pcd.normals)
        self._index = cKDTree(pts)
        self._since_refresh = 0

    def _information(self, source: np.ndarray, T: np.ndarray, sigma: float) -> Registration:
        if self._index is None or self._since_refresh >= self.icp.index_refresh_scans:
            self._refresh_index()
        if len(source) > self.icp.hessian_points:
            source = source[self._rng.choice(len(source), self.icp.hessian_points, replace=False)]
        R, t = T[:3, :3], T[:3, 3]
        world = source @ R.T + t
        dist, idx = self._index.query(world, k=1, distance_upper_bound=3.0 * sigma, workers=1)
        ok = np.isfinite(dist)
        p, n = source[ok], self._normals[idx[ok]]
        residual = np.einsum("ij,ij->i", n, world[ok] - self._map_points[idx[ok]])
        m = n @ R                              # normals in the body frame
        J = np.hstack([np.cross(p, m), m])     # d(n.(R Exp(xi) p + t)) / d(rot, trans)
        w = sigma**2 / (sigma + residual**2) ** 2
        H = (J * w[:, None]).T @ J
        scale = 1.0 / (self.icp.point_sigma_m**2 * self.icp.correlation_points)
        H_trans = H[3:, 3:]
        ev_t = np.linalg.eigvalsh(H_trans)
        ratio = float(ev_t[0] / ev_t[-1]) if ev_t[-1] > 0 else 0.0
        return Registration(T, H * scale, int(ok.sum()), np.linalg.eigvalsh(H), ratio,
                            ratio < self.icp.degenerate_ratio, sigma)
