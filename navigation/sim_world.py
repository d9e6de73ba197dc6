"""The simulator's closed loop (`datasets.sim.ClosedLoopSim`) seen through navigation's three hooks:
the plant, a scan at the robot's pose, and the true clearance of points.

The simulator's 2D scan is the obstacle height band of a LiDAR sweep, in base_link; its returns
are placed in the map frame with the true pose at a height inside the obstacle layer's band.
"""

from __future__ import annotations

import numpy as np


class SimWorld:
    """Wraps a ClosedLoopSim: `plant` (state, step), `scan(true_pose)`, `truth_distance(points_xy)`."""

    def __init__(self, sim, return_height_m: float = 1.0):
        self.sim = sim
        self.plant = sim
        self.return_height_m = return_height_m

    def scan(self, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        scan = self.sim.scan2d(self.sim.pose_at(float(pose[0]), float(pose[1]), float(pose[2])))
        pts = scan.points_xy()
        c, s = np.cos(pose[2]), np.sin(pose[2])
        world = np.column_stack([pose[0] + c * pts[:, 0] - s * pts[:, 1], pose[1] + s * pts[:, 0] + c * pts[:, 1]])
        points = np.column_stack([world, np.full(world.shape[0], self.return_height_m)])
        return points, np.array([pose[0], pose[1], self.return_height_m])

    def truth_distance(self, points_xy: np.ndarray) -> np.ndarray:
        """(..., 2) -> (...) metres to the nearest obstacle, temporary ones included (0 when inside)."""
        pts = np.asarray(points_xy, dtype=np.float64)
        d = self.sim.clearance_m(pts.reshape(-1, 2)) - 0.5 * self.sim.cfg.gt_map.resolution_m
        return np.maximum(d, 0.0).reshape(pts.shape[:-1])


def scenario_world(name: str, start_xy, start_yaw_rad: float, seed: int = 0) -> SimWorld:
    from datasets.sim import ClosedLoopSim, scenario_config

    return SimWorld(ClosedLoopSim(scenario_config(name, seed=seed), start_xy=tuple(start_xy), start_yaw_rad=start_yaw_rad))
