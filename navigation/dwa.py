"""The Dynamic Window Approach local planner (`Dwa.command`), vectorised over all samples and steps.

Each control step: the window of (v, omega) reachable within one control period under the
acceleration limits is sampled; every sample is rolled out as a constant-velocity arc over
sim_time; rollouts whose footprint comes within the margin of an obstacle (or unknown space) in
the local costmap are dropped, and of the rest only those that keep what the space allows remain:
the widest clearance some motion at a creep or faster keeps over the horizon, less 2 cm, capped
by `keep_clear_m()` (`keep_m`). Those are scored as the paper does,
`alpha heading + beta clearance + gamma velocity` (0.6, 0.3, 0.1), each term min-max normalised
across the admissible samples (the paper's sigma):

- heading: 1 - |bearing to the target - yaw| / pi, judged where the robot would stand after one
  control period at the sample and braking to a stop (Fox et al.); within ALIGN_RANGE_M of the
  guide node, the direction the path leaves it in counts too (up to ALIGN_SHARE), so the robot
  straightens before a gap instead of entering it at an angle;
- clearance: 1 - the costmap's cost of the sample's curve, the way Nav2's critics read the
  costmap: along the curve (curvature omega / v, max_speed * sim_time long, whatever the speed),
  the mean of each pose's inflated cost (Nav2 MPPI's cost critic sums them), taken at the
  footprint's nearest point, over 253, or the near-collision cost 1 - clearance / `near_clear_m()`
  where higher. A larger inflation radius therefore makes every curve near an obstacle dearer, and
  in a gap the curves towards the middle are the cheaper (the highest cost along a curve would be
  where the robot stands now, the same for all of them);
- velocity: v / max_speed.

The target is a node of the global path within the lookahead (the paper's guide nodes, slid
across the path to the cheapest cells, `guide_nodes.py`); a node blocked by a new obstacle hands
over to the next free one. In a passage that the robot cannot pass outside the inflated band (some
slid node within the lookahead stays in it) the lookahead shortens to lookahead_m times the path's
smallest clearance within it over the band, at least min_lookahead_m: the robot then follows the
slid nodes, which lie in the passage's middle, instead of heading for a node 2 m on, which it would
reach at an angle (the corridor box at inflation 1.0 m: entered at yaw -0.5 rad, 0.279 m from its
corner, with a fixed 2 m). Large heading errors turn the robot in place; sharp turns (towards the
target, or onto the path's direction at it) are driven slowly, and so is the robot near obstacles
(Nav2 regulated pure pursuit's cost-regulated speed); near the goal the speed is capped so that it
can brake to a stop on the goal; the last centimetres are driven straight, forward or back
(`_settle`), then it turns to the goal's yaw.

The rollouts and the curves are made and read against the costmap's distance field in compiled
passes (`rollout_lookup.py`), the guide nodes' cell reads and slide too (`guide_nodes.py`); what
stays in numpy works on a few hundred values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navigation.config import DwaConfig, FootprintConfig
from navigation.costmap import Costmap
from navigation.footprint import outline_points
from navigation.guide_nodes import cells_at, guide_target, pose_cost, slide_across
from navigation.rollout_lookup import PaddedCostmap

CURVE_BINS = 61  # curvature bins of the obstacle cost, over a heading change of -pi..pi
CURVE_POINTS = 16  # poses along each curve
CREEP_MPS = 0.15  # the slowest motion the clearance rule may leave the robot
KEEP_TOLERANCE_M = 0.02  # how much less than the widest clearance some motion keeps the others may keep
ALIGN_SHARE = 0.5  # the most the path's direction at the guide node counts in the heading error
ALIGN_RANGE_M = 1.5  # from this distance to the guide node in, the path's direction starts to count
NEAR_SPEED_SHARE = 0.3  # of max_speed: the floor of the speed cap near obstacles
ARRIVAL_SPEED_MPS = 0.05  # at most this fast inside the goal tolerance counts as having stopped there
BRAKE_LEAD_PERIODS = 2.0  # control periods of travel the braking profile looks ahead (the drives lag the command)
SETTLE_REACH_M = 0.15  # this close, a goal on the robot's line (within SETTLE_LINE_SHARE of the tolerance) is reached straight
SETTLE_LINE_SHARE = 0.7
SETTLE_GAIN = 2.0  # 1/s: the straight creep's speed per metre along its line to the goal
SETTLE_SPEED_MPS = 0.1  # the fastest straight creep (forward or back)


def wrap(angle):
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def path_direction_rad(path_xy: np.ndarray, xy: np.ndarray, start_index: int, span_m: float = 0.3) -> float | None:
    """The direction (rad) of the path (N, 2), from `start_index` on, where it passes nearest xy (2,),
    over about +- span_m of arc; None for a path of one node."""
    ahead = path_xy[start_index:]
    if ahead.shape[0] < 2:
        return None
    k = int(np.argmin(np.hypot(*(ahead - xy).T)))
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(ahead, axis=0).T))])
    lo = int(np.searchsorted(arc, arc[k] - span_m))
    hi = min(int(np.searchsorted(arc, arc[k] + span_m)), ahead.shape[0] - 1)
    if hi <= lo:
        lo, hi = max(hi - 1, 0), max(hi, 1)
    d = ahead[hi] - ahead[lo]
    return float(np.arctan2(d[1], d[0]))


def goal_along_m(pose, goal) -> float:
    """How far the goal lies ahead of the robot along its heading (m, negative: behind)."""
    return float(np.cos(pose[2]) * (goal[0] - pose[0]) + np.sin(pose[2]) * (goal[1] - pose[1]))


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
        # The curves of the obstacle cost depend on the config alone: a heading change of -pi..pi over
        # the curve's length, CURVE_POINTS poses along it.
        curve_m = self.config.max_speed_mps * self.config.sim_time_s
        self.curve_kappa = np.linspace(-np.pi, np.pi, CURVE_BINS) / curve_m
        self.curve_arc_m = np.linspace(0.0, curve_m, CURVE_POINTS + 1)[1:]
        self.progress_index = 0
        self._goal_reached_xy = None
        self.leave_rad = None  # the path's direction at the current guide node

    def reset(self) -> None:
        self.progress_index = 0
        self._goal_reached_xy = None
        self.leave_rad = None  # the path's direction at the current guide node

    # 1. Where to head: the furthest guide node within the lookahead, shorter in a passage.
    def local_target(self, pose, path_xy: np.ndarray, costmap: Costmap) -> np.ndarray:
        xy = np.asarray(pose[:2], dtype=float)
        near_m = self.near_clear_m(costmap)
        target, self.progress_index = guide_target(
            xy, path_xy, self.progress_index, costmap, self.lookahead_m(xy, path_xy, costmap, near_m),
            near_m, self.config.target_slide_m)
        self.leave_rad = path_direction_rad(path_xy, target, self.progress_index)
        return target

    def lookahead_m(self, xy: np.ndarray, path_xy: np.ndarray, costmap: Costmap, near_m: float | None = None) -> float:
        """The guide node's distance. lookahead_m, unless the path within it leads through a passage
        that the robot cannot pass outside the inflated band (the band of the cost-regulated speed):
        some node, slid across to the cheapest cells as the guide nodes are, stays in the band. Then
        lookahead_m times the smallest clearance of the path's own nodes within it (distance to an
        obstacle less the inscribed radius) over the band, at least min_lookahead_m: a node 2 m on
        lies at the passage's far end and the robot would cut towards it; the slid nodes close ahead
        lie in its middle. Where the space lets the robot leave the band, the far node is reached
        through free space and the lookahead stays. near_m: `near_clear_m()`, when known."""
        cfg = self.config
        near_m = self.near_clear_m(costmap) if near_m is None else near_m
        ahead = path_xy[self.progress_index:]
        index = np.flatnonzero(np.hypot(*(ahead - xy).T) <= cfg.lookahead_m)
        if index.size == 0:
            return cfg.lookahead_m
        band_m = max(costmap.inflation_radius_m - costmap.inscribed_radius_m, near_m)
        clear_m = cells_at(costmap, ahead[index])[1] - costmap.inscribed_radius_m
        inside = clear_m < band_m  # only these can slide (a node beyond the band costs nothing and stays)
        if not inside.any():
            return cfg.lookahead_m
        if cfg.target_slide_m > 0 and ahead.shape[0] > 1:
            index = index[inside]
            directions = ahead[np.minimum(index + 1, ahead.shape[0] - 1)] - ahead[np.maximum(index - 1, 0)]
            slid = slide_across(ahead[index], directions, costmap, cfg.target_slide_m, near_m)
            if float((cells_at(costmap, slid)[1] - costmap.inscribed_radius_m).min()) >= band_m:
                return cfg.lookahead_m
        return float(np.clip(float(clear_m.min()) / band_m * cfg.lookahead_m, cfg.min_lookahead_m, cfg.lookahead_m))

    # 2. The dynamic window and its rollouts.
    def rollouts(self, pose, velocity, v_cap_mps: float, costmap: Costmap, horizon_s: float | None = None):
        """-> samples (N, 2) (v, omega), trajectories (N, T, 3) over min(sim_time, horizon_s) and their
        `step_clearance_m` (N, T), made and read in one compiled pass."""
        cfg = self.config
        v0, w0 = float(velocity[0]), float(velocity[1])
        dt = cfg.control_period_s
        v_lo = max(cfg.min_speed_mps, v0 - cfg.accel_mps2 * dt)
        v_hi = max(v_lo, min(cfg.max_speed_mps, v_cap_mps, v0 + cfg.accel_mps2 * dt))
        w_lo = max(-cfg.max_omega_radps, w0 - cfg.alpha_accel_radps2 * dt)
        w_hi = min(cfg.max_omega_radps, w0 + cfg.alpha_accel_radps2 * dt)
        vs = np.linspace(v_lo, v_hi, cfg.v_samples)
        ws = np.linspace(w_lo, w_hi, cfg.omega_samples)
        steps = self.steps_s if horizon_s is None else self.steps_s[self.steps_s <= max(horizon_s, 2 * cfg.sim_dt_s) + 1e-9]
        padded = self._padded(costmap)
        traj, field_min = padded.arcs(pose, vs, ws, steps, self._body_cells)
        samples = np.column_stack([np.repeat(vs, ws.size), np.tile(ws, vs.size)])
        return samples, traj, self._clearance_of_field(field_min, costmap)

    # 3. What the costmap says along every rollout.
    def step_clearance_m(self, traj: np.ndarray, costmap: Costmap) -> np.ndarray:
        """(N, T, 3) -> (N, T) smallest edge-to-edge distance from the footprint to a lethal or unknown
        cell at each pose (about 0.4 M outline lookups for the defaults, one compiled pass)."""
        return self._clearance_of_field(self._padded(costmap).lookup(traj, self.outline_body), costmap)

    def _clearance_of_field(self, field_min: np.ndarray, costmap: Costmap) -> np.ndarray:
        # Cell centre to cell centre, less a cell (both half cells) and half the outline spacing
        # (the field changes by at most that between two outline points).
        return field_min - costmap.resolution_m - 0.5 * self.config.footprint_spacing_m

    def clearance_m(self, traj: np.ndarray, costmap: Costmap) -> np.ndarray:
        """(N, T, 3) -> (N,) smallest footprint clearance along each rollout."""
        return self.step_clearance_m(traj, costmap).min(axis=1)

    def pose_clearance_m(self, pose, costmap: Costmap) -> float:
        """The footprint clearance at one pose (x, y, yaw)."""
        return float(self.clearance_m(np.asarray(pose, float)[None, None, :], costmap)[0])

    def _padded(self, costmap: Costmap) -> PaddedCostmap:
        if getattr(self, "_padded_of", None) is not costmap:
            reach_m = self.config.max_speed_mps * self.config.sim_time_s + 0.5 * np.hypot(
                self.footprint.length_m, self.footprint.width_m)
            self._padded_map, self._padded_of = PaddedCostmap(costmap, reach_m), costmap
            self._body_cells = self._padded_map.body_cells(self.outline_body)
        return self._padded_map

    def admissible(self, step_clearance: np.ndarray, pose: np.ndarray, costmap: Costmap,
                   speed_mps: np.ndarray | None = None, now_m: float | None = None) -> np.ndarray:
        """(N,) rollouts whose footprint keeps the margin over the whole horizon (as ROS's DWA does:
        a rollout that would touch later is dropped now, before the robot is committed to a corner)
        and, of those, the ones that keep `keep_m` over it.
        When the robot already stands inside the margin (noise, a new obstacle), those that end
        farther out than it is now and dip no deeper on the way, so that it can back out.
        now_m: `pose_clearance_m(pose)`, when known."""
        margin = self.config.collision_margin_m
        now = self.pose_clearance_m(pose, costmap) if now_m is None else now_m
        if now < margin:
            return (step_clearance[:, -1] > now) & (step_clearance.min(axis=1) >= now - 0.02)
        lowest = step_clearance.min(axis=1)
        safe = lowest >= margin
        moving = safe if speed_mps is None else safe & (speed_mps >= CREEP_MPS)
        if not moving.any():
            return safe
        return safe & (lowest >= self.keep_m(float(lowest[moving].max()), costmap))

    def keep_m(self, widest_m: float, costmap: Costmap) -> float:
        """The clearance the admissible motions keep over the horizon (Nav2 MPPI's collision margin,
        as a rule): what the space allows, the widest clearance some motion at a creep or faster
        keeps (`widest_m`) less KEEP_TOLERANCE_M, capped by `keep_clear_m()`, at least the margin.
        A gap wide enough is never passed closer than the cap however the terms weigh; a narrower one
        as far from both sides as the robot can get, where a fixed fallback chain would drop to
        whichever stage some motion still met (in a 1.5 m gap, often the bare margin)."""
        return max(self.config.collision_margin_m, min(self.keep_clear_m(costmap), widest_m - KEEP_TOLERANCE_M))

    def keep_clear_m(self, costmap: Costmap) -> float:
        """The clearance kept whenever some motion can, growing with the inflation radius (see
        DwaConfig): keep_clear_m or the share keep_band_share of the inflated band when wider,
        at most keep_at_inscribed_m + keep_growth x band, at least keep_floor_m."""
        cfg = self.config
        band_m = costmap.inflation_radius_m - costmap.inscribed_radius_m
        grown_m = cfg.keep_at_inscribed_m + cfg.keep_growth * band_m
        return max(cfg.keep_floor_m, min(grown_m, max(cfg.keep_clear_m, cfg.keep_band_share * band_m)))

    def near_clear_m(self, costmap: Costmap) -> float:
        """The clearance below which a pose pays the near-collision cost (and guide nodes slide
        away): keep_clear_m, or the kept clearance where that is smaller (small inflation radii)."""
        return min(self.config.keep_clear_m, self.keep_clear_m(costmap))

    def obstacle_cost(self, step_clearance: np.ndarray, costmap: Costmap) -> np.ndarray:
        """(K, S) footprint clearance of the poses along K curves -> (K,) in [0, 1]: the mean
        `pose_cost` along each curve, the inflated cost taken at the footprint's nearest point
        (`Costmap.cost_of_clearance`), so that a corner swung towards an obstacle counts."""
        cost = costmap.cost_of_clearance(step_clearance)
        return pose_cost(cost, step_clearance, self.near_clear_m(costmap)).mean(axis=1)

    def curve_cost(self, pose: np.ndarray, samples: np.ndarray, costmap: Costmap) -> np.ndarray:
        """(N,) the obstacle cost of each sample's curve (curvature omega / v) followed for
        max_speed * sim_time metres whatever the sample's speed: like Fox et al.'s dist, it depends
        on the curve, not on the speed, so slowing down earns nothing; turning in place costs 1.
        Evaluated on the CURVE_BINS curvature bins that some moving sample reads (the window spans a
        few of them) and read back per sample."""
        length = self.config.max_speed_mps * self.config.sim_time_s
        moving = samples[:, 0] > 0.01
        bin_of = np.clip(samples[:, 1] / np.maximum(samples[:, 0], 1e-6) * length, -np.pi, np.pi)
        index = np.round((bin_of + np.pi) / (2 * np.pi) * (CURVE_BINS - 1)).astype(int)
        cost = np.zeros(CURVE_BINS, np.float32)
        read = np.unique(index[moving])
        if read.size:
            field_min = self._padded(costmap).curves(pose, self.curve_kappa[read], self.curve_arc_m, self._body_cells)
            cost[read] = self.obstacle_cost(self._clearance_of_field(field_min, costmap), costmap)
        return np.where(moving, cost[index], 1.0)

    def _choose(self, samples, traj, clear, target_xy, speed_ref_mps, ok, leave_rad=None):
        """clear : (N,) clearance term in [0, 1]; leave_rad: the path's direction at the target, or None."""
        cfg = self.config
        if not ok.any():
            return None, 0
        # Fox et al.'s heading: judged where the robot would stand after one control period at the
        # sample and braking to a stop, not at the rollout's end (a constant-curvature arc held for
        # sim_time overshoots any turn that should straighten out, so it would favour timid turns).
        stop_s = cfg.control_period_s + samples[:, 0] / cfg.accel_mps2
        step = np.clip(np.round(stop_s / cfg.sim_dt_s).astype(int) - 1, 0, traj.shape[1] - 1)
        end = traj[np.arange(traj.shape[0]), step]
        bearing = np.arctan2(target_xy[1] - end[:, 1], target_xy[0] - end[:, 0])
        error = np.abs(wrap(bearing - end[:, 2]))
        if leave_rad is not None:
            # Near the guide node the path's direction there counts as well (Nav2's path align
            # critic): pure pursuit of a node at a gap's mouth would reach it at an angle.
            near = ALIGN_SHARE * np.clip(1.0 - np.hypot(*(target_xy - end[:, :2]).T) / ALIGN_RANGE_M, 0.0, 1.0)
            error = (1.0 - near) * error + near * np.abs(wrap(leave_rad - end[:, 2]))
        heading = 1.0 - error / np.pi
        speed = samples[:, 0] / max(speed_ref_mps, 1e-9)

        def norm(term):
            kept = term[ok]
            lo, hi = kept.min(), kept.max()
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
        # Arrived once inside the tolerance and (nearly) at rest there: a robot still rolling in would
        # stop wherever it happened to cross the tolerance's edge, not on the goal.
        # At rest also means level with the goal along the heading: a robot that stopped short inside
        # the tolerance creeps on to the goal first (`_settle`).
        along = goal_along_m(pose, goal)
        settled = (abs(float(velocity[0])) <= ARRIVAL_SPEED_MPS and abs(along) < 0.3 * cfg.xy_tolerance_m) or dist_goal < 0.3 * cfg.xy_tolerance_m
        if self._goal_reached_xy is None and dist_goal < cfg.xy_tolerance_m and settled:
            self._goal_reached_xy = goal[:2].copy()
        if self._goal_reached_xy is not None:  # on the spot: turn to the goal yaw, then stop
            if goal.shape[0] < 3 or abs(float(wrap(goal[2] - pose[2]))) < cfg.yaw_tolerance_rad:
                return DwaCommand(0.0, 0.0, "arrived", goal[:2])
            return self._turn(pose, velocity, costmap, float(wrap(goal[2] - pose[2])), "align", goal[:2])
        settle = self._settle(pose, velocity, costmap, goal, dist_goal)
        if settle is not None:
            return settle
        if dist_goal < cfg.approach_radius_m:
            target, self.leave_rad = goal[:2], None
        else:
            target = self.local_target(pose, path_xy, costmap)
        error = float(wrap(np.arctan2(target[1] - pose[1], target[0] - pose[0]) - pose[2]))
        if abs(error) > cfg.rotate_in_place_rad:
            return self._turn(pose, velocity, costmap, error, "rotate", target)
        # Braking profile: at 60 % of the deceleration limit, BRAKE_LEAD_PERIODS control periods of
        # travel ahead (the drives lag the command, more so with any actuation delay), the robot stops
        # on the goal or just short of it, and `_settle` creeps the rest. With one period it crossed
        # the goal at 0.14-0.24 m/s and rolled 1-3 cm past, out of the tolerance when 5-30 ms late.
        ahead_m = dist_goal - abs(float(velocity[0])) * BRAKE_LEAD_PERIODS * cfg.control_period_s
        v_cap = np.sqrt(2.0 * 0.6 * cfg.accel_mps2 * max(ahead_m, 0.0))
        # A sharp turn towards the target, or onto the path's direction at it, is driven slowly
        # (Nav2's curvature-regulated speed): the arcs of a fast robot are wide, and it would swing
        # past the line it is turning onto.
        turn = abs(error) if self.leave_rad is None else max(abs(error), abs(float(wrap(self.leave_rad - pose[2]))))
        v_cap = min(v_cap, cfg.max_speed_mps * max(np.cos(min(turn, 0.5 * np.pi)) ** 2, 0.3))
        # Near obstacles, slower in proportion to the clearance over the inflated band (Nav2 regulated
        # pure pursuit's cost-regulated speed), so that the turns made there are tight.
        band_m = max(costmap.inflation_radius_m - costmap.inscribed_radius_m, self.near_clear_m(costmap))
        now_m = self.pose_clearance_m(pose, costmap)
        v_cap = min(v_cap, cfg.max_speed_mps * max(NEAR_SPEED_SHARE, now_m / band_m))
        # Near the goal the rollouts end where the fastest one would reach it: judged beyond it, every
        # fast rollout would look like it points away from the goal, and the robot would crawl in.
        horizon = dist_goal / max(v_cap, 1e-3) if dist_goal < cfg.approach_radius_m else None
        samples, traj, step_clearance = self.rollouts(pose, velocity, v_cap, costmap, horizon_s=horizon)
        ok = self.admissible(step_clearance, pose, costmap, samples[:, 0], now_m)
        # Standing still always scores well on clearance: it is the last resort, not a choice.
        still = (np.abs(samples[:, 0]) < 0.01) & (np.abs(samples[:, 1]) < 0.01)
        if (ok & ~still).any():
            ok &= ~still
        clear = 1.0 - self.curve_cost(pose, samples, costmap)
        best, n_ok = self._choose(samples, traj, clear, target, cfg.max_speed_mps, ok, self.leave_rad)
        if best is None:
            return DwaCommand(0.0, 0.0, "blocked", target)
        v, w = float(samples[best, 0]), float(samples[best, 1])
        # Creeping to a halt far from the goal is DWA's local minimum: report it so the global plan is redone.
        stalled = v < 0.02 and abs(w) < 0.02 and float(velocity[0]) < 0.05 and dist_goal > cfg.approach_radius_m
        return DwaCommand(v, w, "blocked" if stalled else "track", target, traj[best], n_ok)

    def _settle(self, pose, velocity, costmap, goal, dist_goal) -> DwaCommand | None:
        """The last few centimetres, driven straight: inside the tolerance, still rolling, brake
        without turning; a goal close by on the robot's line (rolled past it, or stopped short) is
        reached forward or back at a creep. Turning round for a goal a few cm behind would cost about
        2 rad on the spot twice, and the localiser drifts sideways while the robot turns. None: the
        goal is not on the robot's line, or the robot is still driving in fast; DWA goes on."""
        cfg = self.config
        v0 = float(velocity[0])
        along = goal_along_m(pose, goal)
        across = float(np.sqrt(max(dist_goal ** 2 - along ** 2, 0.0)))
        inside = dist_goal < cfg.xy_tolerance_m  # then the goal's foot on the robot's line is inside too
        if inside and abs(along) < 0.3 * cfg.xy_tolerance_m:
            return self._straight(pose, velocity, costmap, 0.0, goal[:2])
        off_line = across >= SETTLE_LINE_SHARE * cfg.xy_tolerance_m
        driving_in = along > 0 and v0 > SETTLE_SPEED_MPS  # DWA's braking profile brings it in
        if not inside and (dist_goal >= SETTLE_REACH_M or off_line or driving_in):
            return None
        v_want = np.sign(along) * float(np.clip(SETTLE_GAIN * abs(along), 0.5 * ARRIVAL_SPEED_MPS, SETTLE_SPEED_MPS))
        return self._straight(pose, velocity, costmap, v_want, goal[:2])

    def _straight(self, pose, velocity, costmap, v_want, target) -> DwaCommand:
        """Drive straight at v_want (m/s, either sign) within the acceleration limits, the turn rate
        braked to zero; the footprint swept over the rest of the way is checked."""
        cfg = self.config
        v0, w0 = float(velocity[0]), float(velocity[1])
        dt = cfg.control_period_s
        v = float(np.clip(v_want, v0 - cfg.accel_mps2 * dt, v0 + cfg.accel_mps2 * dt))
        w = float(np.clip(0.0, w0 - cfg.alpha_accel_radps2 * dt, w0 + cfg.alpha_accel_radps2 * dt))
        travel = np.sign(v) * np.linspace(0.0, 0.5 * abs(v) + 0.02, 6)[1:]  # half a second's travel and a little
        traj = np.column_stack([pose[0] + np.cos(pose[2]) * travel, pose[1] + np.sin(pose[2]) * travel,
                                np.full(travel.size, pose[2])])[None]
        margin = cfg.collision_margin_m
        now = float(self.clearance_m(pose[None, None, :], costmap)[0])
        if abs(v) > 1e-6 and float(self.clearance_m(traj, costmap)[0]) < (margin if now >= margin else now + 1e-3):
            return DwaCommand(0.0, 0.0, "blocked", target)
        return DwaCommand(v, w, "track", target, traj[0], 1)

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
