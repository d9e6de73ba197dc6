"""The simulator's world (`datasets.sim.ClosedLoopSim`) as the closed loop's robot: its plant, its
wheel odometry and its 2D scan (the LiDAR sweep's obstacle band, in base_link); and, for scoring
only, the true pose and the true clearance of points."""

from __future__ import annotations

import numpy as np

from datasets.records import LaserScan2D, WheelOdometry


class SimRobot:
    """Wraps a ClosedLoopSim: `step`, `wheel_odometry()`, `scan()`; truth: `true_pose()`,
    `true_velocity()`, `truth_distance(points_xy)`."""

    def __init__(self, sim):
        self.sim = sim

    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> None:
        self.sim.step(v_cmd, omega_cmd, dt)

    def wheel_odometry(self) -> WheelOdometry:
        return self.sim.wheel_odometry()

    def scan(self) -> tuple[LaserScan2D, np.ndarray]:
        """The scan at the true pose now: LaserScan2D in base_link, and T_base_sensor = identity."""
        return self.sim.scan2d(), np.eye(4)

    def true_pose(self) -> np.ndarray:
        s = self.sim.state
        return np.array([s.x_m, s.y_m, s.yaw_rad])

    def true_velocity(self) -> tuple[float, float]:
        s = self.sim.state
        return float(s.v_mps), float(s.omega_radps)

    def truth_distance(self, points_xy: np.ndarray) -> np.ndarray:
        """(..., 2) -> (...) metres to the nearest obstacle, temporary ones included (0 when inside)."""
        pts = np.asarray(points_xy, dtype=np.float64)
        d = self.sim.clearance_m(pts.reshape(-1, 2)) - 0.5 * self.sim.cfg.gt_map.resolution_m
        return np.maximum(d, 0.0).reshape(pts.shape[:-1])


def scenario_robot(name: str, start_xy, start_yaw_rad: float, seed: int = 0) -> SimRobot:
    from datasets.sim import ClosedLoopSim, scenario_config

    return SimRobot(ClosedLoopSim(scenario_config(name, seed=seed), start_xy=tuple(start_xy), start_yaw_rad=start_yaw_rad))
