"""The navigation loop around a simulated robot: sense, localise, replan, DWA, drive.

The simulator owns the world; the loop drives it through a `Robot`: `step(v, omega, dt)`,
`wheel_odometry()` and `scan()` are what a robot has, and all the loop gives the localiser and the
costmaps. `true_pose()`, `true_velocity()` and `truth_distance(points_xy)` are the truth, used only
to log, to score stops and collisions and to measure the localisation error.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from datasets.records import LaserScan2D, OccupancyGrid, WheelOdometry
from navigation.config import NavigationConfig
from navigation.controller import WaypointController
from navigation.footprint import outline_points, transform
from navigation.kinematics import limit_command
from navigation.localisation import Localiser
from navigation.mission import Waypoint
from navigation.run_metrics import speed_phases, waypoint_error


class Robot(Protocol):
    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> None: ...

    def wheel_odometry(self) -> WheelOdometry: ...

    def scan(self) -> tuple[LaserScan2D, np.ndarray]:
        """The latest scan in the sensor frame and T_base_sensor (4, 4)."""

    def true_pose(self) -> np.ndarray: ...

    def true_velocity(self) -> tuple[float, float]: ...

    def truth_distance(self, points_xy: np.ndarray) -> np.ndarray:
        """(..., 2) -> (...) metres to the nearest real obstacle (<= 0 inside)."""


@dataclass
class MissionLog:
    """Per control step, at the instant the command was chosen: t_s (K,), true and estimated poses
    (K, 3), commanded and true (v, omega) (K, 2), whether the localiser said it was lost (K,)."""

    t_s: list = field(default_factory=list)
    true_pose: list = field(default_factory=list)
    est_pose: list = field(default_factory=list)
    command: list = field(default_factory=list)
    velocity: list = field(default_factory=list)
    mode: list = field(default_factory=list)
    lost: list = field(default_factory=list)
    plans: list = field(default_factory=list)

    def arrays(self) -> dict:
        return {k: np.asarray(getattr(self, k)) for k in ("t_s", "true_pose", "est_pose", "command", "velocity", "lost")}


def run_mission(grid: OccupancyGrid, waypoints: list[Waypoint], robot: Robot, localiser: Localiser,
                config: NavigationConfig | None = None,
                events: Callable[[float], None] | None = None) -> tuple[dict, MissionLog]:
    """Drive through the waypoints. Returns (summary, log). The summary's `status` is "completed",
    "no_path" (stopped: no path existed for blocked_timeout_s), "stuck" (stopped: a path existed but
    no admissible motion along it for blocked_timeout_s) or "timeout"; the stop errors are of the
    true pose, the localisation errors of the estimate against it at every control step. While the
    localiser says it is lost the robot is commanded zero velocity (mode "lost"; `stopped_lost_steps`
    and `stopped_lost_s` count them) and the mission waits, up to max_duration_s, for it to recover."""
    cfg = config or NavigationConfig()
    dt = cfg.dwa.control_period_s
    controller = WaypointController(grid, cfg)
    outline = outline_points(cfg.footprint, 0.02)
    log = MissionLog()
    t = 0.0
    status, reason = "completed", ""
    closest_m, collided = np.inf, False
    lost_s, lost_steps = 0.0, 0
    results = []

    for index, wp in enumerate(waypoints):
        controller.start(wp, index)
        while True:
            if t > cfg.mission.max_duration_s:
                lost = f" (stopped {lost_s:.1f} s of it while the localiser was lost)" if lost_s > 0 else ""
                status, reason = "timeout", f"waypoint {index} not reached within {cfg.mission.max_duration_s:.0f} s{lost}"
                break
            if events is not None:
                events(t)
            # 1. What the robot has: odometry and a scan; the localiser turns them into a pose.
            odom = robot.wheel_odometry()
            scan, T_base_sensor = robot.scan()
            fix = localiser.update(odom, scan, T_base_sensor)
            est = fix.pose
            if fix.lost:  # as the live navigator: zero velocity, nothing drawn or planned on a lost pose
                command, mode = (0.0, 0.0), "lost"
                lost_s, lost_steps = lost_s + dt, lost_steps + 1
            else:
                # 2. The scan into the obstacle layer; replan, DWA with the velocity the wheels report.
                controller.observe(scan, T_base_sensor, est)
                # The controller's clock runs only while it drives: a stop while lost eats no blocked timeout.
                step = controller.step(t - lost_s, est, (float(odom.linear_mps[0]), float(odom.angular_radps[2])))
                if step.outcome is not None:
                    status, reason = step.outcome, controller.reason
                    break
                command, mode = (step.v_mps, step.omega_radps), step.mode
            _record(log, t, robot, est, command, mode, fix.lost)  # estimate and truth at the same instant
            if mode == "arrived":
                results.append(waypoint_error(robot.true_pose(), wp, controller.path))
                break
            # 3. Drive; score the footprint against the real obstacles.
            v, w = limit_command(command[0], command[1], cfg.kinematics)
            robot.step(float(v), float(w), dt)
            t += dt
            d = float(robot.truth_distance(transform(outline, robot.true_pose())).min())
            closest_m, collided = min(closest_m, d), collided or d <= 0.0
        if status != "completed":
            break
        for _ in range(int(round(wp.dwell_s / dt))):  # the stop at the waypoint: odometry only, no scans
            robot.step(0.0, 0.0, dt)
            t += dt
            fix = localiser.update(robot.wheel_odometry())
            _record(log, t, robot, fix.pose, (0.0, 0.0), "dwell", fix.lost)
    log.plans = controller.plans
    arrays = log.arrays()
    summary = {
        "status": status, "reason": reason if status != "completed" else "",
        "waypoints_reached": len(results), "waypoints": results, "replans": controller.replans, "escapes": controller.escapes,
        "blocked_steps": controller.blocked_steps, "stopped_lost_steps": lost_steps, "stopped_lost_s": lost_s,
        "duration_s": t, "collided": bool(collided),
        "closest_obstacle_m": float(closest_m) if np.isfinite(closest_m) else None,
        "driven_length_m": float(np.hypot(*np.diff(arrays["true_pose"][:, :2], axis=0).T).sum()) if len(log.t_s) > 1 else 0.0,
    }
    for key in ("lateral_m", "longitudinal_m", "heading_deg"):
        values = np.abs([r[key] for r in results]) if results else np.array([np.nan])
        summary[f"{key}_mean"] = float(np.mean(values))
        summary[f"{key}_std"] = float(np.std(values))
    summary.update(localisation_errors(arrays))
    if len(log.t_s) > 1:
        summary.update(speed_phases(arrays["t_s"], arrays["velocity"][:, 0], cfg.mission.cruise_speed_mps))
    return summary, log


def localisation_errors(arrays: dict) -> dict:
    """RMSE and max of the estimated against the true pose over the logged steps (position m, yaw deg)."""
    if len(arrays["t_s"]) == 0:
        return {"localisation_rmse_m": None, "localisation_max_m": None,
                "localisation_yaw_rmse_deg": None, "localisation_yaw_max_deg": None, "localisation_lost_s": 0.0}
    err = arrays["est_pose"] - arrays["true_pose"]
    position = np.hypot(err[:, 0], err[:, 1])
    yaw = np.degrees(np.abs((err[:, 2] + np.pi) % (2 * np.pi) - np.pi))
    dt = np.diff(arrays["t_s"], prepend=0.0)
    return {"localisation_rmse_m": float(np.sqrt(np.mean(position ** 2))), "localisation_max_m": float(position.max()),
            "localisation_yaw_rmse_deg": float(np.sqrt(np.mean(yaw ** 2))), "localisation_yaw_max_deg": float(yaw.max()),
            "localisation_lost_s": float(dt[arrays["lost"].astype(bool)].sum())}


def _record(log: MissionLog, t, robot: Robot, est, command, mode, lost: bool) -> None:
    log.t_s.append(t)
    log.true_pose.append(robot.true_pose())
    log.est_pose.append(np.asarray(est, dtype=float))
    log.command.append(command)
    log.velocity.append(robot.true_velocity())
    log.mode.append(mode)
    log.lost.append(bool(lost))
