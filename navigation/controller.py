"""One waypoint at a time, one control step at a time: costmaps, plan/replan, DWA, arrival.

The offline closed loop and the live node both drive through `WaypointController.step`, so that
plan, replan, DWA and arrival logic exist once. The caller owns time, the localiser and the robot.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from datasets.records import LaserScan2D, OccupancyGrid
from navigation.config import NavigationConfig
from navigation.costmap import INSCRIBED
from navigation.costmaps import LayeredCostmap
from navigation.dwa import Dwa
from navigation.escape import REACH_M, EscapeDriver
from navigation.errors import NavigationError, StartTrapped
from navigation.localisation import compose, planar_pose
from navigation.mission import Waypoint


class ControlStep(NamedTuple):
    """The command of one step. mode: DWA's ("track", "rotate", "align", "arrived", "blocked"),
    "waiting" (no path yet) or "escape" (the manoeuvre out of a tight spot, `escape_for`); outcome:
    None while driving on, else "no_path" or "stuck" (give up)."""

    v_mps: float
    omega_radps: float
    mode: str
    outcome: str | None = None


class WaypointController:
    """Layered costmap, global planner and DWA on `grid`, heading for one waypoint at a time."""

    def __init__(self, grid: OccupancyGrid, config: NavigationConfig | None = None):
        from navigation.planners import GlobalPlanner

        self.config = cfg = config or NavigationConfig()
        self.layered = LayeredCostmap(grid, cfg.costmap, cfg.footprint)
        # Replanning from where the robot is: it may stand in inflation after dodging an obstacle.
        replan_cfg = dataclasses.replace(cfg.planner, snap_tolerance_m=max(cfg.planner.snap_tolerance_m, 0.5))
        self.planner = GlobalPlanner(replan_cfg)
        self.escape_planner = GlobalPlanner(dataclasses.replace(cfg.planner, snap_tolerance_m=REACH_M))
        self.dwa = Dwa(dataclasses.replace(cfg.dwa, max_speed_mps=cfg.mission.cruise_speed_mps), cfg.footprint)
        self.plans: list[np.ndarray] = []
        self.replans = self.blocked_steps = 0
        self.escapes: list[dict] = []  # the manoeuvres driven out of tight spots (Escape.summary)
        self.reason = ""
        self.start(None, 0)

    def start(self, waypoint: Waypoint | None, index: int) -> None:
        """Head for `waypoint` (the `index`-th of the mission) from the next step on."""
        self.waypoint, self.index = waypoint, index
        if waypoint is not None:
            self.goal = np.array([waypoint.x, waypoint.y] + ([waypoint.yaw] if waypoint.yaw is not None else []))
        self.path, self.last_plan_t, self.unreachable_since, self.force = None, -np.inf, None, True
        self.blocked_since = None
        self.escape, self.check_escape = None, waypoint is not None
        self.dwa.reset()

    def observe(self, scan: LaserScan2D, T_base_sensor: np.ndarray, pose: np.ndarray) -> None:
        """A scan (sensor frame) into the obstacle layer, placed with the estimate `pose` (3,)."""
        sensor = compose(pose, planar_pose(T_base_sensor))
        self.layered.obstacles.update_xy(scan_to_map(scan, sensor), sensor[:2])

    def observe_points(self, points_xyz: np.ndarray, T_base_sensor: np.ndarray, pose: np.ndarray) -> None:
        """A 3D sweep (N, 3) in the sensor frame into the obstacle layer: the returns within the
        costmap's height band above base_link, placed with the estimate `pose` (3,)."""
        base = np.asarray(points_xyz, dtype=np.float64) @ T_base_sensor[:3, :3].T + T_base_sensor[:3, 3]
        c, s = np.cos(pose[2]), np.sin(pose[2])
        world = np.column_stack([pose[0] + c * base[:, 0] - s * base[:, 1], pose[1] + s * base[:, 0] + c * base[:, 1], base[:, 2]])
        sensor = compose(pose, planar_pose(T_base_sensor))
        self.layered.obstacles.update(world, np.array([sensor[0], sensor[1], T_base_sensor[2, 3]]))

    def step(self, t_s: float, pose: np.ndarray, velocity: tuple[float, float]) -> ControlStep:
        """The command at time t_s (s, the caller's clock) for the estimate `pose` (3,) and the
        measured (v m/s, omega rad/s)."""
        cfg, dwa = self.config, self.dwa
        # 0. Out of a tight spot first, on the spot or by a short manoeuvre, where DWA could not turn.
        if self.check_escape:
            self.check_escape = False
            try:
                escape = self.escape_for(pose)
            except StartTrapped as exc:
                self.reason = f"waypoint {self.index}: the robot at {exc}"
                return ControlStep(0.0, 0.0, "blocked", "stuck")
            self.escape = None if escape is None else EscapeDriver(escape, cfg.dwa, t_s)
            if escape is not None:
                self.escapes.append({"waypoint": self.index, **escape.summary()})
        if self.escape is not None:
            command = self.escape.command(pose, velocity, t_s)
            if command is not None:
                return ControlStep(command[0], command[1], "escape")
            self.escape, self.force = None, True  # done (or overdue: DWA and its stuck timeout take over)
        local = self.layered.local_costmap(pose[:2])
        # 1. Replan when the path ahead runs into an obstacle, or on the replan period.
        if self.path is not None and t_s - self.last_plan_t >= cfg.mission.replan_period_s:
            ahead = self.path[dwa.progress_index:]
            near = np.hypot(*(ahead - pose[:2]).T) < 0.5 * cfg.costmap.local_size_m - 0.5
            self.force |= bool((local.cost_at(ahead[near]) >= INSCRIBED).any())
        if self.force:
            self.force = False
            try:
                plan = self.planner.plan(self.layered.global_costmap(), pose[:2], self.goal[:2], self.waypoint.yaw)
                self.path, self.last_plan_t, self.unreachable_since = plan.path_xy, t_s, None
                self.plans.append(plan.path_xy)
                dwa.reset()
                self.replans += 1
            except NavigationError as exc:
                self.path, self.last_plan_t = None, t_s
                self.unreachable_since = t_s if self.unreachable_since is None else self.unreachable_since
                self.reason = str(exc)
                if t_s - self.unreachable_since >= cfg.mission.blocked_timeout_s:
                    return ControlStep(0.0, 0.0, "waiting", "no_path")
        # 2. DWA on the local costmap.
        if self.path is None:
            self.force = t_s - self.last_plan_t >= cfg.mission.replan_period_s
            return ControlStep(0.0, 0.0, "waiting")
        cmd = dwa.command(pose, velocity, local, self.path, self.goal)
        if cmd.mode != "blocked":
            self.blocked_since = None
            return ControlStep(cmd.v_mps, cmd.omega_radps, cmd.mode)
        self.blocked_steps += 1
        self.blocked_since = t_s if self.blocked_since is None else self.blocked_since
        self.force = t_s - self.last_plan_t >= cfg.mission.replan_period_s
        if t_s - self.blocked_since >= cfg.mission.blocked_timeout_s:
            self.reason = f"no admissible motion towards waypoint {self.index} for {t_s - self.blocked_since:.1f} s"
            return ControlStep(cmd.v_mps, cmd.omega_radps, cmd.mode, "stuck")
        return ControlStep(cmd.v_mps, cmd.omega_radps, cmd.mode)

    def escape_for(self, pose: np.ndarray):
        """The manoeuvre (`navigation.escape.Escape`) that gets the robot at `pose` (3,) out to where
        DWA can follow the plan to the current waypoint, or None where DWA can start from there: the
        footprint keeps the clearance DWA keeps, or the robot already faces the plan in the open.
        Raises StartTrapped where the footprint overlaps an obstacle or no manoeuvre is found."""
        from navigation.escape import RELEASE_CLEAR_M, FootprintChecker, ReleaseTest, plan_escape
        from navigation.planners import traversable

        pose = np.asarray(pose, dtype=np.float64)
        local = self.layered.local_costmap(pose[:2])
        if self.dwa.pose_clearance_m(pose, local) >= self.dwa.keep_clear_m(local):
            return None
        # The mapped trunks as the map has them, not a cell wider where the first scan's returns
        # on their surfaces fell: a start the map check passed by less than a cell stays passable.
        costmap, planner = self.layered.surface_costmap(), self.escape_planner.config
        if FootprintChecker(costmap, self.config.footprint, 0.01, lethal_only=True).clearance_m(pose[None])[0][0] > 0.0 and \
                FootprintChecker(costmap, self.config.footprint, 0.01).clearance_m(pose[None])[0][0] <= 0.0:
            return None  # only unknown space under the footprint: DWA backs out of it as before
        try:
            path = self.escape_planner.plan(costmap, pose[:2], self.goal[:2], self.waypoint.yaw).path_xy
        except NavigationError:  # the normal plan reports it
            path = None
        checker = FootprintChecker(costmap, self.config.footprint, RELEASE_CLEAR_M + 0.05)
        release = ReleaseTest(checker, traversable(costmap, planner.allow_unknown, planner.clearance_margin_m), path, pose[:2])
        escape = plan_escape(checker, release, pose)
        return escape if len(escape.kinds) else None


def scan_to_map(scan: LaserScan2D, sensor_pose: np.ndarray) -> np.ndarray:
    """The scan's returns (M, 2) in the map frame, the sensor at `sensor_pose` (3,)."""
    pts = scan.points_xy()
    c, s = np.cos(sensor_pose[2]), np.sin(sensor_pose[2])
    return np.column_stack([sensor_pose[0] + c * pts[:, 0] - s * pts[:, 1], sensor_pose[1] + s * pts[:, 0] + c * pts[:, 1]])
