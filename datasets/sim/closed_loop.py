"""The simulator driven from outside: navigation owns the loop and calls the plant and the sensors.

    sim = ClosedLoopSim(scenario_config("obstacles"), start_xy=(-3.0, 2.0), start_yaw_rad=0.0)
    oid = sim.add_obstacle(ObstacleConfig("box", xy=(8.0, 2.0), size=(0.5, 0.5, 1.0), temporary=True))
    grid = sim.ground_truth_map()                   # static map (temporary obstacles left out)
    state = sim.step(0.5, 0.1, 0.1)                # PlantState after 100 ms of (v, omega)
    odom = sim.wheel_odometry()                     # WheelOdometry now (odom frame, identity at the start; drifts)
    scan = sim.scan2d()                             # LaserScan2D in base_link at the current pose
    clear = sim.footprint_clearance_m(state.x_m, state.y_m, state.yaw_rad)  # truth, for scoring only

Poses are T_map_base (4, 4) on the terrain, in the world ("map") frame of the ground-truth map.
"""

from __future__ import annotations

import numpy as np

from datasets.records import LaserScan2D, LidarScan, OccupancyGrid, WheelOdometry
from datasets.sim.config import ObstacleConfig, OdometryConfig, SimConfig
from datasets.sim.gt_map import ground_truth_map
from datasets.sim.lidar import LidarModel
from datasets.sim.mounting import extrinsics
from datasets.sim.robot import PlantState, SkidSteerPlant, pose_on_terrain
from datasets.sim.scenarios import plan
from datasets.sim.sensors import OdometryIntegrator, scan2d_from_sweep
from datasets.sim.world import World


class PlantWithOdometry:
    """A plant and its wheel odometry, integrated from the wheel speeds at the odometry's rate while
    the plant is driven (the drift of OdometryConfig: scale and track-width errors, blind to slip)."""

    def __init__(self, plant: SkidSteerPlant, cfg: OdometryConfig, seed: int = 0):
        self.plant = plant
        self.odometry = OdometryIntegrator(cfg, seed, plant.robot.turn_slip)
        self._period_s = 1.0 / cfg.rate_hz
        self._last = self.odometry.update(int(round(plant.t_s * 1e9)), 0.0, 0.0, 0.0)

    @property
    def state(self) -> PlantState:
        return self.plant.state

    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> PlantState:
        """Hold (v_cmd m/s, omega_cmd rad/s) for dt seconds; returns the true state after it."""
        n = max(1, int(round(dt / self._period_s)))
        for _ in range(n):
            state = self.plant.step(v_cmd, omega_cmd, dt / n)
            self._last = self.odometry.update(int(round(state.t_s * 1e9)), state.wheel_v_mps,
                                              state.wheel_omega_radps, dt / n)
        return state

    def wheel_odometry(self) -> WheelOdometry:
        """The latest odometry: T_odom_base (identity where the plant started) and the measured twist."""
        return self._last


class ClosedLoopSim:
    """One world, one robot, its sensors; stepped by the caller."""

    def __init__(self, cfg: SimConfig, start_xy=None, start_yaw_rad: float | None = None):
        self.cfg = cfg
        self.world = World(cfg.world, cfg.seed)
        if start_xy is None:
            start_xy, default_yaw, _ = plan(cfg, self.world)
            start_yaw_rad = default_yaw if start_yaw_rad is None else start_yaw_rad
        self.plant = SkidSteerPlant(cfg.robot, self.world.ground, start_xy, start_yaw_rad or 0.0, seed=cfg.seed)
        self.mounts = extrinsics(cfg.mount)
        self.lidar = LidarModel(cfg.lidar, cfg.seed)
        self.driven = PlantWithOdometry(self.plant, cfg.odometry, cfg.seed)
        self.odometry = self.driven.odometry
        self._clearance: tuple | None = None

    # -- the robot ---------------------------------------------------------------------------
    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> PlantState:
        """Drive with (v_cmd m/s, omega_cmd rad/s) for dt seconds."""
        return self.driven.step(v_cmd, omega_cmd, dt)

    def wheel_odometry(self) -> WheelOdometry:
        """The latest wheel odometry (T_odom_base and the measured body twist), stamped now."""
        return self.driven.wheel_odometry()

    @property
    def state(self) -> PlantState:
        return self.plant.state

    def pose(self) -> np.ndarray:
        """(4, 4) true T_map_base now."""
        return self.plant.pose

    def pose_at(self, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
        """(4, 4) T_map_base of the robot standing at a planar pose."""
        return pose_on_terrain(self.world.ground, self.cfg.robot, x_m, y_m, yaw_rad)[0]

    # -- sensors -----------------------------------------------------------------------------
    def scan3d(self, T_map_base: np.ndarray | None = None, noise: bool = True) -> LidarScan:
        """A full sweep in lidar_link from a standing robot at T_map_base (default: now)."""
        T = self.pose() if T_map_base is None else np.asarray(T_map_base, np.float64)
        stamp = int(round(self.plant.t_s * 1e9))
        return self.lidar.sweep_at(self.world.scene(), T @ self.mounts["lidar_link"], stamp, noise)

    def scan2d(self, T_map_base: np.ndarray | None = None, noise: bool = True) -> LaserScan2D:
        """The height band of `scan3d` as a LaserScan in base_link."""
        return scan2d_from_sweep(self.scan3d(T_map_base, noise), self.mounts["lidar_link"], self.cfg.scan2d)

    # -- world -------------------------------------------------------------------------------
    def add_obstacle(self, obstacle: ObstacleConfig) -> int:
        self._clearance = None
        return self.world.add_obstacle(obstacle)

    def remove_obstacle(self, obstacle_id: int) -> None:
        self._clearance = None
        self.world.remove_obstacle(obstacle_id)

    def ground_truth_map(self, include_temporary: bool = False) -> OccupancyGrid:
        """The obstacle band (cfg.gt_map) rendered from the geometry, in the map frame."""
        return ground_truth_map(self.world, self.cfg.gt_map, include_temporary=include_temporary)

    def clearance_m(self, xy) -> np.ndarray:
        """(N, 2) points -> (N,) distance (m) to the nearest occupied band cell, temporary obstacles included."""
        import cv2

        if self._clearance is None:
            grid = self.ground_truth_map(include_temporary=True)
            free = (grid.data != OccupancyGrid.OCCUPIED).astype(np.uint8)
            self._clearance = (grid, cv2.distanceTransform(free, cv2.DIST_L2, 5) * grid.resolution_m)
        grid, distance = self._clearance
        rc = grid.world_to_grid(np.atleast_2d(xy))
        inside = grid.inside(rc)
        rc = np.clip(rc, 0, np.array(grid.shape) - 1)
        return np.where(inside, distance[rc[:, 0], rc[:, 1]], np.inf)

    def footprint_clearance_m(self, x_m: float, y_m: float, yaw_rad: float) -> float:
        """Distance from the footprint rectangle's outline to the nearest obstacle (0: overlapping)."""
        r = self.cfg.robot
        u = np.linspace(-0.5, 0.5, 11)
        ring = np.vstack([np.column_stack([u * r.footprint_length_m, np.full_like(u, s * r.footprint_width_m / 2)]) for s in (-1, 1)] +
                         [np.column_stack([np.full_like(u, s * r.footprint_length_m / 2), u * r.footprint_width_m]) for s in (-1, 1)])
        inner = np.column_stack([np.repeat(u, 11) * r.footprint_length_m, np.tile(u, 11) * r.footprint_width_m])
        c, s = np.cos(yaw_rad), np.sin(yaw_rad)
        points = np.vstack([ring, inner]) @ np.array([[c, s], [-s, c]]) + [x_m, y_m]
        d = self.clearance_m(points)
        return 0.0 if np.any(d[len(ring):] <= self.cfg.gt_map.resolution_m) else float(max(d[:len(ring)].min() - self.cfg.gt_map.resolution_m / 2, 0.0))
