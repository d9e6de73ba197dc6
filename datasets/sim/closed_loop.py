"""The simulator driven from outside: navigation closes the loop through a controller callback.

    sim = ClosedLoopSim(scenario_config("obstacles"), start_xy=(-3.0, 2.0), start_yaw_rad=0.0)
    oid = sim.add_obstacle(ObstacleConfig("box", xy=(8.0, 2.0), size=(0.5, 0.5, 1.0), temporary=True))
    grid = sim.ground_truth_map()                   # static map (temporary obstacles left out)
    state = sim.step(0.5, 0.1, 0.05)               # PlantState after 50 ms of (v, omega)
    scan = sim.scan2d()                             # LaserScan2D in base_link at the current pose
    result = sim.run(controller, duration_s=60.0)   # controller(t_s, Observation) -> (v, omega) | None

Poses are T_map_base (4, 4) on the terrain, in the world ("map") frame of the ground-truth map.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Optional

import numpy as np

from datasets.records import LaserScan2D, LidarScan, OccupancyGrid, Trajectory, WheelOdometry
from datasets.sim.config import ObstacleConfig, SimConfig
from datasets.sim.errors import SimError
from datasets.sim.gt_map import ground_truth_map
from datasets.sim.lidar import LidarModel
from datasets.sim.mounting import extrinsics
from datasets.sim.robot import PlantState, SkidSteerPlant, pose_on_terrain
from datasets.sim.scenarios import plan
from datasets.sim.sensors import OdometryIntegrator, scan2d_from_sweep
from datasets.sim.world import World


@dataclass(frozen=True)
class Observation:
    """What a controller sees each control step."""

    t_s: float
    state: PlantState           # true planar state (x, y, yaw, velocities)
    T_map_base: np.ndarray      # (4, 4) true pose on the terrain
    odometry: WheelOdometry     # wheel odometry (odom frame, starts at identity; drifts)
    scan: LaserScan2D | None    # 2D scan in base_link (None unless asked for)


@dataclass(frozen=True)
class ClosedLoopResult:
    trajectory: Trajectory      # true T_map_base at every control step
    commands: np.ndarray        # (N, 2) v_mps, omega_radps sent
    min_clearance_m: float      # closest the footprint came to an obstacle (0: touched)
    collided: bool
    finished: bool              # the controller returned None before the time ran out
    duration_s: float


Controller = Callable[[float, Observation], Optional[tuple[float, float]]]


class ClosedLoopSim:
    """One world, one robot, its sensors; stepped by the caller or by `run`."""

    def __init__(self, cfg: SimConfig, start_xy=None, start_yaw_rad: float | None = None):
        self.cfg = cfg
        self.world = World(cfg.world, cfg.seed)
        if start_xy is None:
            start_xy, default_yaw, _ = plan(cfg, self.world)
            start_yaw_rad = default_yaw if start_yaw_rad is None else start_yaw_rad
        self.plant = SkidSteerPlant(cfg.robot, self.world.ground, start_xy, start_yaw_rad or 0.0, seed=cfg.seed)
        self.mounts = extrinsics(cfg.mount)
        self.lidar = LidarModel(cfg.lidar, cfg.seed)
        self.odometry = OdometryIntegrator(cfg.odometry, cfg.seed, cfg.robot.turn_slip)
        self._clearance: tuple | None = None

    # -- the robot ---------------------------------------------------------------------------
    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> PlantState:
        """Drive with (v_cmd m/s, omega_cmd rad/s) for dt seconds."""
        state = self.plant.step(v_cmd, omega_cmd, dt)
        self._last_odom = self.odometry.update(int(round(state.t_s * 1e9)), state.wheel_v_mps, state.wheel_omega_radps, dt)
        return state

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

    # -- the loop ----------------------------------------------------------------------------
    def run(self, controller: Controller, duration_s: float, control_rate_hz: float = 10.0,
            with_scan: bool = True, stop_on_collision: bool = True) -> ClosedLoopResult:
        """Call `controller(t_s, Observation)` at `control_rate_hz` until it returns None or time runs out."""
        if duration_s <= 0 or control_rate_hz <= 0:
            raise SimError("closed loop needs a positive duration_s and control_rate_hz")
        dt = 1.0 / control_rate_hz
        t0 = self.plant.t_s
        stamps, poses, commands = [], [], []
        min_clear, collided, finished = np.inf, False, False
        self._last_odom = self.odometry.update(int(round(t0 * 1e9)), 0.0, 0.0, 0.0)
        for k in range(int(np.ceil(duration_s * control_rate_hz - 1e-9))):
            state = self.plant.state
            T = self.pose()
            stamps.append(int(round(state.t_s * 1e9)))
            poses.append(T)
            clear = self.footprint_clearance_m(state.x_m, state.y_m, state.yaw_rad)
            min_clear = min(min_clear, clear)
            if clear <= 0.0:
                collided = True
                if stop_on_collision:
                    break
            scan = self.scan2d(T) if with_scan else None
            command = controller(state.t_s - t0, Observation(state.t_s - t0, state, T, self._last_odom, scan))
            if command is None:
                finished = True
                break
            commands.append(command)
            self.step(float(command[0]), float(command[1]), dt)
        return ClosedLoopResult(Trajectory(np.array(stamps, np.int64), np.array(poses), "map"),
                                np.array(commands, np.float64).reshape(-1, 2), float(min_clear), collided, finished,
                                self.plant.t_s - t0)
