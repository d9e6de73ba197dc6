"""The navigation loop around a simulated robot: localise, sense, replan, DWA, drive.

The simulator owns the world; navigation only calls it through three hooks:
  plant.state -> an object with x_m, y_m, yaw_rad, v_mps, omega_radps (and plant.step(v, omega, dt)
  returns the next one), `scan(true_pose) -> (points_xyz (N, 3), sensor_xyz (3,))` in the map
  frame, and optionally `truth_distance(points_xy (M, 2)) -> (M,)` metres from each point to the
  nearest real obstacle (negative inside), used only to score collisions and the closest approach.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from datasets.records import OccupancyGrid
from navigation.config import NavigationConfig
from navigation.costmap import INSCRIBED
from navigation.costmaps import LayeredCostmap
from navigation.dwa import Dwa
from navigation.errors import NavigationError
from navigation.footprint import outline_points, transform
from navigation.kinematics import limit_command
from navigation.localisation import Localiser, NoisyGroundTruth
from navigation.mission import Waypoint
from navigation.planners import GlobalPlanner
from navigation.run_metrics import speed_phases, waypoint_error


class Plant(Protocol):
    @property
    def state(self): ...

    def step(self, v_cmd: float, omega_cmd: float, dt: float): ...


@dataclass
class MissionLog:
    """Per control step: t_s (K,), true and estimated poses (K, 3), commanded and actual (v, omega) (K, 2)."""

    t_s: list = field(default_factory=list)
    true_pose: list = field(default_factory=list)
    est_pose: list = field(default_factory=list)
    command: list = field(default_factory=list)
    velocity: list = field(default_factory=list)
    mode: list = field(default_factory=list)
    plans: list = field(default_factory=list)

    def arrays(self) -> dict:
        return {k: np.asarray(getattr(self, k)) for k in ("t_s", "true_pose", "est_pose", "command", "velocity")}


def _pose(state) -> np.ndarray:
    return np.array([state.x_m, state.y_m, state.yaw_rad])


def run_mission(grid: OccupancyGrid, waypoints: list[Waypoint], plant: Plant,
                scan: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                config: NavigationConfig | None = None, localiser: Localiser | None = None,
                truth_distance: Callable[[np.ndarray], np.ndarray] | None = None,
                events: Callable[[float], None] | None = None) -> tuple[dict, MissionLog]:
    """Drive through the waypoints. Returns (summary, log). The summary's `status` is "completed",
    "no_path" (stopped: no path existed for blocked_timeout_s), "stuck" (stopped: a path existed but
    no admissible motion along it for blocked_timeout_s) or "timeout"."""
    cfg = config or NavigationConfig()
    dt = cfg.dwa.control_period_s
    dwa_cfg = dataclasses.replace(cfg.dwa, max_speed_mps=cfg.mission.cruise_speed_mps)
    layered = LayeredCostmap(grid, cfg.costmap, cfg.footprint)
    # Replanning from where the robot is: it may stand in inflation after dodging an obstacle.
    replan_cfg = dataclasses.replace(cfg.planner, snap_tolerance_m=max(cfg.planner.snap_tolerance_m, 0.5))
    planner = GlobalPlanner(replan_cfg)
    dwa = Dwa(dwa_cfg, cfg.footprint)
    localiser = localiser or NoisyGroundTruth(cfg.localisation)
    outline = outline_points(cfg.footprint, 0.02)
    log = MissionLog()
    state = plant.state
    t = 0.0
    status, reason = "completed", ""
    closest_m, collided = np.inf, False
    results, arrivals, replans, blocked_steps = [], [], 0, 0

    for index, wp in enumerate(waypoints):
        goal = np.array([wp.x, wp.y] + ([wp.yaw] if wp.yaw is not None else []))
        path, last_plan_t, unreachable_since, force = None, -np.inf, None, True
        blocked_since = None
        dwa.reset()
        while True:
            if t > cfg.mission.max_duration_s:
                status, reason = "timeout", f"waypoint {index} not reached within {cfg.mission.max_duration_s:.0f} s"
                break
            if events is not None:
                events(t)
            true = _pose(state)
            est = localiser.estimate(true, t)
            points, sensor = scan(true)
            layered.obstacles.update(points, sensor)
            local = layered.local_costmap(est[:2])
            if path is not None and t - last_plan_t >= cfg.mission.replan_period_s:
                ahead = path[dwa.progress_index:]
                near = np.hypot(*(ahead - est[:2]).T) < 0.5 * cfg.costmap.local_size_m - 0.5
                force |= bool((local.cost_at(ahead[near]) >= INSCRIBED).any())
            if force:
                force = False
                try:
                    plan = planner.plan(layered.global_costmap(), est[:2], goal[:2], wp.yaw)
                    path, last_plan_t, unreachable_since = plan.path_xy, t, None
                    log.plans.append(plan.path_xy)
                    dwa.reset()
                    replans += 1
                except NavigationError as exc:
                    path, last_plan_t = None, t
                    unreachable_since = t if unreachable_since is None else unreachable_since
                    reason = str(exc)
                    if t - unreachable_since >= cfg.mission.blocked_timeout_s:
                        status = "no_path"
                        break
            if path is None:
                cmd_v, cmd_w, mode = 0.0, 0.0, "waiting"
                force = t - last_plan_t >= cfg.mission.replan_period_s
            else:
                cmd = dwa.command(est, (state.v_mps, state.omega_radps), local, path, goal)
                cmd_v, cmd_w, mode = cmd.v_mps, cmd.omega_radps, cmd.mode
                if mode == "blocked":
                    blocked_steps += 1
                    blocked_since = t if blocked_since is None else blocked_since
                    force = t - last_plan_t >= cfg.mission.replan_period_s
                    if t - blocked_since >= cfg.mission.blocked_timeout_s:
                        status, reason = "stuck", f"no admissible motion towards waypoint {index} for {t - blocked_since:.1f} s"
                        break
                else:
                    blocked_since = None
                if mode == "arrived":
                    results.append(waypoint_error(true, wp, path))
                    arrivals.append(len(log.t_s))
                    break
            v, w = limit_command(cmd_v, cmd_w, cfg.kinematics)
            state = plant.step(float(v), float(w), dt)
            t += dt
            _record(log, t, state, est, (cmd_v, cmd_w), mode)
            if truth_distance is not None:
                d = float(truth_distance(transform(outline, _pose(state))).min())
                closest_m, collided = min(closest_m, d), collided or d <= 0.0
        if status != "completed":
            break
        for _ in range(int(round(wp.dwell_s / dt))):  # the stop at the waypoint
            state = plant.step(0.0, 0.0, dt)
            t += dt
            _record(log, t, state, _pose(state), (0.0, 0.0), "dwell")
    arrays = log.arrays()
    summary = {
        "status": status, "reason": reason if status != "completed" else "",
        "waypoints_reached": len(results), "waypoints": results, "replans": replans,
        "blocked_steps": blocked_steps, "duration_s": t, "collided": bool(collided),
        "closest_obstacle_m": float(closest_m) if np.isfinite(closest_m) else None,
        "driven_length_m": float(np.hypot(*np.diff(arrays["true_pose"][:, :2], axis=0).T).sum()) if len(log.t_s) > 1 else 0.0,
    }
    for key in ("lateral_m", "longitudinal_m", "heading_deg"):
        values = np.abs([r[key] for r in results]) if results else np.array([np.nan])
        summary[f"{key}_mean"] = float(np.mean(values))
        summary[f"{key}_std"] = float(np.std(values))
    if len(log.t_s) > 1:
        summary.update(speed_phases(arrays["t_s"], arrays["velocity"][:, 0], cfg.mission.cruise_speed_mps))
    return summary, log


def _record(log: MissionLog, t, state, est, command, mode) -> None:
    log.t_s.append(t)
    log.true_pose.append(_pose(state))
    log.est_pose.append(np.asarray(est, dtype=float))
    log.command.append(command)
    log.velocity.append((state.v_mps, state.omega_radps))
    log.mode.append(mode)
