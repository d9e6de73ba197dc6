"""The simulator's world (`datasets.sim.ClosedLoopSim`) as the closed loop's robot: its plant, its
wheel odometry and its 2D scan (the LiDAR sweep sliced as offline `orchard-localize` slices a bag's
sweeps, levelled on the base's tilt from the simulated IMU as the live localiser levels them:
`navigation.sim_levelling`); and, for scoring only, the true pose and the true clearance of points."""

from __future__ import annotations

import numpy as np

from datasets.records import LaserScan2D, WheelOdometry


class SimRobot:
    """Wraps a ClosedLoopSim: `step`, `wheel_odometry()`, `scan()`; truth: `true_pose()`,
    `true_velocity()`, `truth_distance(points_xy)`. level_sweeps: slice each sweep level on the
    base's tilt from the simulated IMU (its noise and biases, the samples that came so far), as
    the live localiser does; never on the plant's own attitude, which a robot does not have."""

    def __init__(self, sim, level_sweeps: bool = True):
        from navigation.sim_levelling import SimImuLevelling
        from slam.config import LocalizeConfig

        self.sim, self.level_sweeps = sim, level_sweeps
        self.slicing = LocalizeConfig()   # its projection is orchard-map's, the maps' own; its level_* settings
        self.imu = SimImuLevelling(sim, self.slicing) if level_sweeps and sim.cfg.imu.enabled else None
        self.levelling = ("off (level_sweeps: false)" if not level_sweeps else "none (the simulated robot has no IMU)"
                          if self.imu is None else f"the simulated IMU, {self.slicing.level_window_s:g} s windows")

    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> None:
        """The plant driven for dt in odometry periods (as the simulator steps it), the IMU sampled after each."""
        if self.imu is None:
            self.sim.step(v_cmd, omega_cmd, dt)
            return
        n = max(1, int(round(dt / (self.imu.period_ns * 1e-9))))
        for _ in range(n):
            self.sim.step(v_cmd, omega_cmd, dt / n)
            self.imu.tick()

    def wheel_odometry(self) -> WheelOdometry:
        return self.sim.wheel_odometry()

    def scan(self) -> tuple[LaserScan2D, np.ndarray]:
        """The sweep at the true pose now, sliced as offline `orchard-localize` slices a bag's sweeps
        (mapping.scan_slice, its obstacle band above the ground; levelled: in the level frame at
        base_link's place and heading): the LaserScan2D and T_base_sensor, the slice's origin."""
        from mapping.scan_slice import slice_sweep
        from slam.localize_inputs import levelled_mount

        cfg = self.slicing
        sweep, T_base_lidar = self.sim.scan3d(), self.sim.mounts["lidar_link"]
        points = sweep.points @ T_base_lidar[:3, :3].T + T_base_lidar[:3, 3]
        if self.imu is not None:
            # On a slope the LiDAR 0.8 m up leans off the base's vertical and the band with it: cut
            # level, as the localisers do (slam.base_tilt), on the vertical the IMU sees in base_link.
            R_level_base = self.imu.rotation_at(sweep.stamp_ns)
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
