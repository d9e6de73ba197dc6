"""The simulator's world (`datasets.sim.ClosedLoopSim`) as the closed loop's robot: its plant, its
wheel odometry and its 2D scan (the LiDAR sweep sliced and levelled on the base's tilt as offline
`orchard-localize` slices a bag's sweeps); and, for scoring only, the true pose and the true
clearance of points."""

from __future__ import annotations

import numpy as np

from datasets.records import LaserScan2D, WheelOdometry


class SimRobot:
    """Wraps a ClosedLoopSim: `step`, `wheel_odometry()`, `scan()`; truth: `true_pose()`,
    `true_velocity()`, `truth_distance(points_xy)`. level_sweeps: slice each sweep level on the
    base's tilt (the IMU's attitude, as an AHRS gives it: the plant's roll and pitch, noise-free)."""

    def __init__(self, sim, level_sweeps: bool = True):
        from slam.config import LocalizeConfig

        self.sim, self.level_sweeps = sim, level_sweeps
        self.slicing = LocalizeConfig()   # its projection is orchard-map's, the maps' own
        self.levelling = "the simulator's attitude (roll, pitch)" if level_sweeps else "off (level_sweeps: false)"

    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> None:
        self.sim.step(v_cmd, omega_cmd, dt)

    def wheel_odometry(self) -> WheelOdometry:
        return self.sim.wheel_odometry()

    def scan(self) -> tuple[LaserScan2D, np.ndarray]:
        """The sweep at the true pose now, sliced as offline `orchard-localize` slices a bag's sweeps
        (mapping.scan_slice, its obstacle band above the ground; levelled: in the level frame at
        base_link's place and heading): the LaserScan2D and T_base_sensor, the slice's origin."""
        from mapping.scan_slice import slice_sweep
        from slam.base_tilt import level_rotation
        from slam.localize_inputs import levelled_mount

        cfg = self.slicing
        sweep, T_base_lidar = self.sim.scan3d(), self.sim.mounts["lidar_link"]
        points = sweep.points @ T_base_lidar[:3, :3].T + T_base_lidar[:3, 3]
        if self.level_sweeps:
            # On a slope the LiDAR 0.8 m up leans off the base's vertical and the band with it: cut
            # level, as offline (slam.base_tilt), on the vertical seen in base_link.
            R_level_base = level_rotation(self.sim.pose()[2:3, :3])[0]
            points, T_base_lidar = points @ R_level_base.T, levelled_mount(T_base_lidar, R_level_base)
        sliced = slice_sweep(points, T_base_lidar, sweep.stamp_ns, cfg.projection, cfg.slice_bin_deg,
                             cfg.slice_range_max_m, "base_link")
        return sliced.scan, sliced.T_base_slice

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


def scenario_robot(name: str, start_xy, start_yaw_rad: float, seed: int = 0, level_sweeps: bool = True) -> SimRobot:
    from datasets.sim import ClosedLoopSim, scenario_config

    return SimRobot(ClosedLoopSim(scenario_config(name, seed=seed), start_xy=tuple(start_xy), start_yaw_rad=start_yaw_rad),
                    level_sweeps)
