"""The Dynamic Window Approach local planner (`Dwa.command`), vectorised over all samples and steps.

Each control step: the window of (v, omega) reachable within one control period under the
acceleration limits is sampled; every sample is rolled out as a constant-velocity arc over
sim_time; rollouts whose footprint comes within the margin of an obstacle (or unknown space) in
the local costmap are dropped; the rest are scored `alpha heading + beta clearance + gamma velocity`
(clearance as Fox et al.'s dist along each sample's curve), each term
min-max normalised across the admissible samples (the paper's sigma). The target is the furthest
node of the global path within the lookahead (the paper's guide nodes); a node blocked by a new
obstacle hands over to the next free one. Large heading errors turn the robot in place, and near
the goal the speed is capped so that it can brake to a stop on the goal, then turn to its yaw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navigation.config import DwaConfig, FootprintConfig
from navigation.costmap import Costmap
from navigation.footprint import outline_points
from navigation.guide_nodes import guide_target


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class DwaCommand:
    """mode: "track", "rotate", "align" (turning to the goal yaw), "arrived" or "blocked".
    trajectory : (T, 3) the chosen rollout (x, y, yaw), or None."""

    v_mps: float
    omega_radps: float
    mode: str
    target_xy: np.ndarray | None = None
    trajectory: np.ndarray | None = None
    n_admissible: int = 0


class Dwa:
    def __init__(self, config: DwaConfig | None = None, footprint: FootprintConfig | None = None):
        self.config = config or DwaConfig()
        self.footprint = footprint or FootprintConfig()
        self.outline_body = outline_points(self.footprint, self.config.footprint_spacing_m)
        self.steps_s = np.arange(1, int(round(self.config.sim_time_s / self.config.sim_dt_s)) + 1) * self.config.sim_dt_s
        self.progress_index = 0
        self._goal_reached_xy = None

    def reset(self) -> None:
        self.progress_index = 0
        self._goal_reached_xy = None

    # 1. Where to head: the furthest guide node within the lookahead.
    def local_target(self, pose, path_xy: np.ndarray, costmap: Costmap) -> np.ndarray:
        target, self.progress_index = guide_target(
            np.asarray(pose[:2], dtype=float), path_xy, self.progress_index, costmap, self.config.lookahead_m,
            self.footprint.inscribed_radius_m + self.config.clearance_cap_m)
        return target

    # 2. The dynamic window and its rollouts.
    def rollouts(self, pose, velocity, v_cap_mps: float, horizon_s: float | None = None):
        """-> samples (N, 2) (v, omega) and trajectories (N, T, 3) over min(sim_time, horizon_s)."""
        cfg = self.config
        v0, w0 = float(velocity[0]), float(velocity[1])
        dt = cfg.control_period_s
        v_lo = max(cfg.min_speed_mps, v0 - cfg.accel_mps2 * dt)
        v_hi = max(v_lo, min(cfg.max_speed_mps, v_cap_mps, v0 + cfg.accel_mps2 * dt))
        w_lo = max(-cfg.max_omega_radps, w0 - cfg.alpha_accel_radps2 * dt)
        w_hi = min(cfg.max_omega_radps, w0 + cfg.alpha_accel_radps2 * dt)
        vs = np.linspace(v_lo, v_hi, cfg.v_samples)
        ws = np.linspace(w_lo, w_hi, cfg.omega_samples)
        v, w = (a.ravel() for a in np.meshgrid(vs, ws, indexing="ij"))
        steps = self.steps_s if horizon_s is None else self.steps_s[self.steps_s <= max(horizon_s, 2 * cfg.sim_dt_s) + 1e-9]
        t = steps[None, :]
        yaw0 = float(pose[2])
        yaw = yaw0 + w[:, None] * t
        straight = np.abs(w) < 1e-6
        w_safe = np.where(straight, 1.0, w)[:, None]
        x = np.where(straight[:, None], v[:, None] * t * np.cos(yaw0), v[:, None] / w_safe * (np.sin(yaw) - np.sin(yaw0)))
        y = np.where(straight[:, None], v[:, None] * t * np.sin(yaw0), -v[:, None] / w_safe * (np.cos(yaw) - np.cos(yaw0)))
        traj = np.stack([x + pose[0], y + pose[1], yaw], axis=-1)
        return np.column_stack([v, w]), traj

    # 3. Footprint clearance of every rollout.
    def step_clearance_m(self, traj: np.ndarray, costmap: Costmap) -> np.ndarray:
        """(N, T, 3) -> (N, T) smallest edge-to-edge distance from the footprint to an obstacle cell.

        Works in float32 cell units on a zero-padded distance field (so no bounds tests; the cell
        arithmetic is the OccupancyGrid convention inlined for this hot path): the
        footprint outline of every pose of every rollout is looked up at once (N * T * P cells,
        about 0.4 M for the defaults)."""
        res = costmap.resolution_m
        field, pad, width = self._field(costmap)
        body = (self.outline_body / res).astype(np.float32)  # (P, 2)
        cx = ((traj[..., 0] - costmap.origin_xy[0]) / res + pad).astype(np.float32)[..., None]
        cy = ((traj[..., 1] - costmap.origin_xy[1]) / res + pad).astype(np.float32)[..., None]
        c = np.cos(traj[..., 2]).astype(np.float32)[..., None]
        s = np.sin(traj[..., 2]).astype(np.float32)[..., None]
        col = (cx + c * body[:, 0] - s * body[:, 1]).astype(np.int32)
        row = (cy + s * body[:, 0] + c * body[:, 1]).astype(np.int32)
        flat = row * np.int32(width) + col
        np.clip(flat, 0, field.size - 1, out=flat)
        d = field.take(flat).min(axis=-1)
        # Cell centre to cell centre, less a cell (both half cells) and half the outline spacing
        # (the field changes by at most that between two outline points).
        return d - res - 0.5 * self.config.footprint_spacing_m

    def clearance_m(self, traj: np.ndarray, costmap: Costmap) -> np.ndarray:
        """(N, T, 3) -> (N,) smallest footprint clearance along each rollout."""
        return self.step_clearance_m(traj, costmap).min(axis=1)

    def _field(self, costmap: Costmap):
        """The distance field, its border ring zeroed and padded with zeros wide enough for any
        rollout from the window's centre: poses past the window count as blocked.
        Returns (flat field, pad in cells, padded width)."""
        if getattr(self, "_field_of", None) is not costmap:
            reach_m = self.config.max_speed_mps * self.config.sim_time_s + 0.5 * np.hypot(
                self.footprint.length_m, self.footprint.width_m)
            pad = int(np.ceil(reach_m / costmap.resolution_m)) + 2
            field = costmap.distance_m.astype(np.float32, copy=True)
            field[[0, -1], :] = 0.0
            field[:, [0, -1]] = 0.0
            field = np.pad(field, pad)
            self._field_cache, self._field_of = (field.ravel(), pad, field.shape[1]), costmap
        return self._field_cache

    def admissible(self, step_clearance: np.ndarray, pose: np.ndarray, costmap: Costmap) -> np.ndarray:
        """(N,) rollouts whose footprint keeps the margin over the whole horizon (as ROS's DWA does:
        a rollout that would touch later is dropped now, before the robot is committed to a corner).
        When the robot already stands inside the margin (noise, a new obstacle), those that end
        farther out than it is now and dip no deeper on the way, so that it can back out."""
        margin = self.config.collision_margin_m
        now = float(self.clearance_m(np.asarray(pose, float)[None, None, :], costmap)[0])
        if now >= margin:
            return step_clearance.min(axis=1) >= margin
        return (step_clearance[:, -1] > now) & (step_clearance.min(axis=1) >= now - 0.02)

    def curve_clearance(self, pose: np.ndarray, samples: np.ndarray, costmap: Costmap) -> np.ndarray:
        """(N,) Fox et al.'s dist: how far along the curve of each sample (curvature omega / v,
        followed for max_speed * sim_time metres whatever the sample's speed) the footprint stays
        farther than clearance_cap_m from obstacles, as a fraction of that length. It depends on
        the curve, not on the speed, so slowing down earns nothing; turning in place scores 0.
        Evaluated on 61 curvature bins and read back per sample."""
        cfg = self.config
        length = cfg.max_speed_mps * cfg.sim_time_s
        turn = np.linspace(-np.pi, np.pi, 61)  # heading change over the curve's length
        s = np.linspace(0.0, length, 17)[1:]
        kappa = turn / length
        yaw = pose[2] + kappa[:, None] * s[None, :]
        k_safe = np.where(np.abs(kappa) < 1e-9, 1.0, kappa)[:, None]
        straight = (np.abs(kappa) < 1e-9)[:, None]
        x = np.where(straight, s * np.cos(pose[2]), (np.sin(yaw) - np.sin(pose[2])) / k_safe)
        y = np.where(straight, s * np.sin(pose[2]), -(np.cos(yaw) - np.cos(pose[2])) / k_safe)
        arcs = np.stack([x + pose[0], y + pose[1], yaw], axis=-1)
        near = self.step_clearance_m(arcs, costmap) < cfg.clearance_cap_m
        dist = np.where(near.any(axis=1), s[np.argmax(near, axis=1)] - s[0], length) / length
        moving = samples[:, 0] > 0.01
        bin_of = np.clip(samples[:, 1] / np.maximum(samples[:, 0], 1e-6) * length, -np.pi, np.pi)
        index = np.round((bin_of + np.pi) / (2 * np.pi) * (turn.size - 1)).astype(int)
        return np.where(moving, dist[index], 0.0)

    def _choose(self, samples, traj, clear, target_xy, speed_ref_mps, ok):
        """clear : (N,) clearance term in [0, 1]."""
        cfg = self.config
        if not ok.any():
            return None, 0
        end = traj[:, -1, :]
        bearing = np.arctan2(target_xy[1] - end[:, 1], target_xy[0] - end[:, 0])
        heading = 1.0 - np.abs(wrap(bearing - end[:, 2])) / np.pi
        speed = samples[:, 0] / max(speed_ref_mps, 1e-9)

        def norm(term):
            lo, hi = term[ok].min(), term[ok].max()
            return (term - lo) / (hi - lo) if hi - lo > 1e-12 else np.zeros_like(term)

        score = cfg.alpha_heading * norm(heading) + cfg.beta_clearance * norm(clear) + cfg.gamma_velocity * norm(speed)
        score = np.where(ok, score, -np.inf)
        return int(np.argmax(score)), int(ok.sum())

    def command(self, pose, velocity, costmap: Costmap, path_xy: np.ndarray, goal=None) -> DwaCommand:
        """pose (x, y, yaw), velocity (v, omega) now; the local costmap; the global path (N, 2);
        goal (x, y, yaw) or (x, y) to stop at (defaults to the path's end)."""
        cfg = self.config
        pose = np.asarray(pose, dtype=float)
        goal = np.asarray(path_xy[-1] if goal is None else goal, dtype=float)
        dist_goal = float(np.hypot(*(goal[:2] - pose[:2])))
        if self._goal_reached_xy is not None and not np.allclose(self._goal_reached_xy, goal[:2]):
            self._goal_reached_xy = None
        if self._goal_reached_xy is None and dist_goal < cfg.xy_tolerance_m:
            self._goal_reached_xy = goal[:2].copy()
        if self._goal_reached_xy is not None:  # on the spot: turn to the goal yaw, then stop
            if goal.shape[0] < 3 or abs(float(wrap(goal[2] - pose[2]))) < cfg.yaw_tolerance_rad:
                return DwaCommand(0.0, 0.0, "arrived", goal[:2])
            return self._turn(pose, velocity, costmap, float(wrap(goal[2] - pose[2])), "align", goal[:2])
        target = goal[:2] if dist_goal < cfg.approach_radius_m else self.local_target(pose, path_xy, costmap)
        error = float(wrap(np.arctan2(target[1] - pose[1], target[0] - pose[0]) - pose[2]))
        if abs(error) > cfg.rotate_in_place_rad:
            return self._turn(pose, velocity, costmap, error, "rotate", target)
        # Braking profile: at 60 % of the deceleration limit, one control period of travel ahead
        # (the drives lag the command), the robot stops on the goal.
        ahead_m = dist_goal - abs(float(velocity[0])) * cfg.control_period_s - 0.5 * cfg.xy_tolerance_m
        v_cap = np.sqrt(2.0 * 0.6 * cfg.accel_mps2 * max(ahead_m, 0.0))
        # Near the goal the rollouts end where the fastest one would reach it: judged beyond it, every
        # fast rollout would look like it points away from the goal, and the robot would crawl in.
        horizon = dist_goal / max(v_cap, 1e-3) if dist_goal < cfg.approach_radius_m else None
        samples, traj = self.rollouts(pose, velocity, v_cap, horizon_s=horizon)
        step_clearance = self.step_clearance_m(traj, costmap)
        ok = self.admissible(step_clearance, pose, costmap)
        # Standing still always scores well on clearance: it is the last resort, not a choice.
        still = (np.abs(samples[:, 0]) < 0.01) & (np.abs(samples[:, 1]) < 0.01)
        if (ok & ~still).any():
            ok &= ~still
        clear = self.curve_clearance(pose, samples, costmap)
        best, n_ok = self._choose(samples, traj, clear, target, cfg.max_speed_mps, ok)
        if best is None:
            return DwaCommand(0.0, 0.0, "blocked", target)
        v, w = float(samples[best, 0]), float(samples[best, 1])
        # Creeping to a halt far from the goal is DWA's local minimum: report it so the global plan is redone.
        stalled = v < 0.02 and abs(w) < 0.02 and float(velocity[0]) < 0.05 and dist_goal > cfg.approach_radius_m
        return DwaCommand(v, w, "blocked" if stalled else "track", target, traj[best], n_ok)

    def _turn(self, pose, velocity, costmap, error_rad, mode, target) -> DwaCommand:
        """Turn in place towards `error_rad`, slowing down first; the swept footprint is checked."""
        cfg = self.config
        v0, w0 = float(velocity[0]), float(velocity[1])
        dt = cfg.control_period_s
        v = max(0.0, v0 - cfg.accel_mps2 * dt)
        # Proportional turn rate, at least a slow creep, at most what can still stop on the heading.
        w_stop = np.sqrt(2.0 * 0.7 * cfg.alpha_accel_radps2 * abs(error_rad))
        w_want = np.sign(error_rad) * min(cfg.max_omega_radps, max(1.5 * abs(error_rad), 0.05), w_stop)
        w = float(np.clip(w_want, w0 - cfg.alpha_accel_radps2 * dt, w0 + cfg.alpha_accel_radps2 * dt))
        horizon = min(cfg.sim_time_s, abs(error_rad) / max(abs(w), 1e-3) + cfg.sim_dt_s)
        t = self.steps_s[self.steps_s <= horizon + 1e-9]
        t = t if t.size else self.steps_s[:1]
        traj = np.column_stack([np.full(t.size, pose[0]), np.full(t.size, pose[1]), pose[2] + w * t])[None]
        margin = cfg.collision_margin_m
        now = float(self.clearance_m(pose[None, None, :], costmap)[0])
        swept = float(self.clearance_m(traj, costmap)[0])
        if abs(w) > 1e-6 and swept < (margin if now >= margin else now + 1e-3):
            return DwaCommand(0.0, 0.0, "blocked", target)
        return DwaCommand(v, w, mode, target, traj[0], 1)
