"""Where the particle filter's particles start: around a given pose, or spread over the map's free
space (global localisation, and the random poses of recovery)."""

from __future__ import annotations

import numpy as np

from datasets.records import OccupancyGrid
from slam import errors
from slam.config import AmclConfig
from slam.motion_model import wrap_angle
from slam.sensor_model import free_mask, occupied_mask


def global_particle_count(config: AmclConfig) -> int:
    """How many particles a global start spreads (and a search may keep): at least max_particles."""
    return max(config.global_particles, config.max_particles)


def _pose_text(pose) -> str:
    return f"({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f})"


class FreeSpace:
    """The map's free cells, to draw poses from, and its obstacles, to check a given pose."""

    def __init__(self, grid: OccupancyGrid):
        self.grid = grid
        self._free_rc = np.argwhere(free_mask(grid))
        self._occupied = occupied_mask(grid)

    def random_poses(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n, 3) poses uniform over the free cells (anywhere within a cell), with uniform yaw."""
        if len(self._free_rc) == 0:
            raise errors.NoFreeSpaceError("the map has no free cell to spread particles over")
        rc = self._free_rc[rng.integers(0, len(self._free_rc), n)]
        xy = self.grid.grid_to_world(rc) + (rng.random((n, 2)) - 0.5) * self.grid.resolution_m
        return np.column_stack([xy, rng.uniform(-np.pi, np.pi, n)])

    def check_pose(self, pose: np.ndarray) -> np.ndarray:
        """pose as (3,) float, refused when not three finite numbers, outside the map or in an obstacle."""
        pose = np.asarray(pose, dtype=np.float64).reshape(-1)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise errors.LocalisationError(f"initial pose must be three finite numbers x, y, yaw, got {pose}")
        rc = self.grid.world_to_grid(pose[:2])
        if not self.grid.inside(rc):
            (x0, y0), (h, w) = self.grid.origin_xy, self.grid.shape
            res = self.grid.resolution_m
            raise errors.PoseOutsideMapError(
                f"initial pose {_pose_text(pose)} lies outside the map "
                f"(x {x0:.2f}..{x0 + w * res:.2f} m, y {y0:.2f}..{y0 + h * res:.2f} m)")
        if self._occupied[rc[0], rc[1]]:
            raise errors.PoseInObstacleError(
                f"initial pose {_pose_text(pose)} lies inside an obstacle (map cell row {rc[0]}, col {rc[1]})")
        return pose


def initial_covariance(config: AmclConfig, covariance: np.ndarray | None) -> np.ndarray:
    """covariance (3, 3) over x, y, yaw checked, or the config's initial_cov_xx/yy/aa."""
    if covariance is None:
        covariance = np.diag([config.initial_cov_xx, config.initial_cov_yy, config.initial_cov_aa])
    covariance = np.asarray(covariance, dtype=np.float64)
    if covariance.shape != (3, 3) or not np.all(np.isfinite(covariance)) \
            or not np.allclose(covariance, covariance.T) or np.linalg.eigvalsh(covariance).min() < -1e-12:
        raise errors.LocalisationError("initial covariance must be a symmetric positive semi-definite 3x3 matrix")
    return covariance


def poses_around(pose: np.ndarray, covariance: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 3) poses drawn from the normal distribution around pose (3,) with covariance (3, 3)."""
    vals, vecs = np.linalg.eigh(covariance)
    noise = rng.standard_normal((n, 3)) * np.sqrt(np.maximum(vals, 0.0))
    particles = pose + noise @ vecs.T
    particles[:, 2] = wrap_angle(particles[:, 2])
    return particles
