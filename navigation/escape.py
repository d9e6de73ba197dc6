"""Getting out of a tight start: a robot standing where DWA cannot turn (between two trunks of a
row, facing along it) first drives a short manoeuvre of turns on the spot and straight moves,
checked with its real footprint polygon against the obstacle cells; then the global plan and DWA
take over (what a Nav2 state-lattice plan for a robot that turns on the spot would begin with).

`plan_escape` searches the manoeuvre breadth-first: turns of ROTATE_STEP_RAD and moves of
MOVE_STEP_M, forward or back, every pose swept on the way ESCAPE_MARGIN_M clear of the obstacle
cells (lethal or unknown), the centre at most REACH_M from the start, at most MAX_MOVES motions,
until the robot stands where the planner may start (its centre on a traversable cell), faces the
plan within ALIGN_RAD and can drive FREE_AHEAD_M straight on. `EscapeDriver` drives it on the
pose estimate, segment by segment.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from navigation.config import DwaConfig, FootprintConfig
from navigation.costmap import LETHAL, Costmap
from navigation.errors import StartTrapped
from navigation.footprint import polygon, polygons_to_cells_m, transform

ROTATE_STEP_RAD = np.radians(10.0)
MOVE_STEP_M = 0.1
SWEEP_STEP_M = 0.02  # the most any footprint point travels between two checked poses of a motion
ESCAPE_MARGIN_M = 0.05  # footprint clearance kept on the way: the localisation's few cm and the drive's
REACH_M = 2.0  # how far from the start the manoeuvre may take the robot's centre
MAX_MOVES = 60  # motions of the search (a turn of 90 deg is 9)
ALIGN_RAD = 0.2  # at the end the robot faces the plan this well (DWA then tracks instead of turning)
ALIGN_LOOKAHEAD_M = 1.0  # ... the bearing to the plan this far beyond its point nearest the robot
FREE_AHEAD_M = 0.5  # ... and can drive this far straight on
RELEASE_CLEAR_M = 0.15  # ... keeping this much clearance (DWA's own reading of it is about 0.09 m less)
BIN_M = 0.05  # the search's position bins (headings are the lattice's own)
POSES_PER_CHUNK = 1024  # footprint checks per pass, bounding the (poses x cells) arrays


class FootprintChecker:
    """The exact clearance (m) of the footprint polygon at many poses from a costmap's obstacle
    cells (lethal or unknown, outside the map counting as unknown; or lethal only), up to `limit_m`."""

    def __init__(self, costmap: Costmap, footprint: FootprintConfig, limit_m: float, lethal_only: bool = False):
        self.costmap, self.limit_m = costmap, float(limit_m)
        self.body = polygon(footprint)
        self.circumscribed_m = float(np.hypot(0.5 * footprint.length_m, 0.5 * footprint.width_m))
        res = costmap.resolution_m
        # A cell whose centre lies farther than this from the pose's cell centre is beyond the limit.
        self.reach_m = self.circumscribed_m + self.limit_m + 1.5 * res
        n = int(np.ceil(self.reach_m / res))
        offsets = np.stack(np.mgrid[-n:n + 1, -n:n + 1], axis=-1).reshape(-1, 2)
        self.offsets = offsets[np.hypot(offsets[:, 0], offsets[:, 1]) * res <= self.reach_m]
        self.blocked = costmap.cost == LETHAL if lethal_only else costmap.distance_m <= 1e-6
        self.outside_blocked = not lethal_only

    def clearance_m(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """poses (N, 3) -> (clearance (N,) m, at most limit_m; nearest obstacle cell centre (N, 2),
        NaN where none is within the limit)."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        out = np.full(poses.shape[0], self.limit_m)
        nearest = np.full((poses.shape[0], 2), np.nan)
        # Poses whose centre is far from every obstacle need no polygon test.
        near = np.flatnonzero(self.costmap.distance_at(poses[:, :2]) <= self.reach_m + self.costmap.resolution_m)
        for lo in range(0, near.size, POSES_PER_CHUNK):  # chunks of poses, not cells
            index = near[lo:lo + POSES_PER_CHUNK]
            d, xy = self._exact(poses[index])
            out[index], nearest[index] = d, xy
        return out, nearest

    def centre_distance_m(self, pose: np.ndarray) -> float:
        """The distance (m) from the pose's centre to the nearest obstacle cell's square, at most reach_m."""
        cm = self.costmap
        cells = cm.world_to_grid(np.asarray(pose, dtype=np.float64)[:2]) + self.offsets
        inside = cm.inside(cells)
        clipped = np.clip(cells, 0, np.array(cm.shape) - 1)
        blocked = self.blocked[clipped[:, 0], clipped[:, 1]] & inside | (~inside & self.outside_blocked)
        if not blocked.any():
            return self.reach_m
        gap = np.maximum(np.abs(cm.grid_to_world(cells[blocked]) - pose[:2]) - 0.5 * cm.resolution_m, 0.0)
        return float(np.hypot(gap[:, 0], gap[:, 1]).min())

    def _exact(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        cm, h = self.costmap, self.costmap.shape
        cells = cm.world_to_grid(poses[:, :2])[:, None, :] + self.offsets[None]  # (N, K, 2)
        inside = cm.inside(cells)
        clipped = np.clip(cells, 0, np.array(h) - 1)
        blocked = self.blocked[clipped[..., 0], clipped[..., 1]] & inside
        if self.outside_blocked:
            blocked |= ~inside
        i, k = np.nonzero(blocked)
        out = np.full(poses.shape[0], self.limit_m)
        nearest = np.full((poses.shape[0], 2), np.nan)
        if i.size == 0:
            return out, nearest
        centres = cm.grid_to_world(cells[i, k])
        d = polygons_to_cells_m(transform(self.body, poses)[i], centres, 0.5 * cm.resolution_m)
        order = np.lexsort((d, i))  # per pose, its nearest cell first
        first = order[np.r_[True, i[order][1:] != i[order][:-1]]]
        close = d[first] < self.limit_m
        out[i[first[close]]] = d[first[close]]
        nearest[i[first[close]]] = centres[first[close]]
        return out, nearest


@dataclass(frozen=True)
class Escape:
    """poses : (K + 1, 3) the start and the pose (x, y, yaw) after each of the K segments.
    kinds : K of "turn" (on the spot) or "move" (straight, forward or back). clearance_m : the
    smallest footprint clearance swept on the way."""

    poses: np.ndarray
    kinds: tuple[str, ...]
    clearance_m: float

    def summary(self) -> dict:
        steps = np.diff(self.poses, axis=0)
        moved = float(np.hypot(steps[:, 0], steps[:, 1]).sum())
        turned = float(np.abs((steps[:, 2] + np.pi) % (2 * np.pi) - np.pi).sum())
        return {"segments": len(self.kinds), "moved_m": moved, "turned_deg": float(np.degrees(turned)),
                "clearance_m": self.clearance_m, "end": [float(v) for v in self.poses[-1]]}


def _where(pose) -> str:
    return f"({pose[0]:.2f}, {pose[1]:.2f}, yaw {np.degrees(pose[2]):.0f} deg)"


class ReleaseTest:
    """Where the manoeuvre may end: the centre on a cell the planner may start from (`passable`,
    (H, W) bool), facing the plan `path_xy` (N, 2) within ALIGN_RAD (any heading without a plan)
    and FREE_AHEAD_M of straight drive RELEASE_CLEAR_M clear."""

    def __init__(self, checker: FootprintChecker, passable: np.ndarray, path_xy: np.ndarray | None,
                 start_xy: np.ndarray):
        self.checker, self.passable = checker, passable
        self.path = None
        if path_xy is not None and len(path_xy) > 1:
            arc = np.r_[0.0, np.cumsum(np.hypot(*np.diff(path_xy, axis=0).T))]
            keep = arc <= REACH_M + ALIGN_LOOKAHEAD_M + np.hypot(*(path_xy[0] - start_xy)) + 1.0
            self.path, self.arc = path_xy[keep], arc[keep]

    def __call__(self, poses: np.ndarray) -> np.ndarray:
        """(N, 3) -> (N,) bool; also sets `error_rad` (N,), each pose's heading error to the plan."""
        cm = self.checker.costmap
        rc = cm.world_to_grid(poses[:, :2])
        ok = cm.inside(rc)
        ok[ok] = self.passable[rc[ok, 0], rc[ok, 1]]
        self.error_rad = np.zeros(poses.shape[0])
        if self.path is not None:
            nearest = np.argmin(np.hypot(poses[:, None, 0] - self.path[None, :, 0], poses[:, None, 1] - self.path[None, :, 1]), axis=1)
            ahead = np.minimum(np.searchsorted(self.arc, self.arc[nearest] + ALIGN_LOOKAHEAD_M), len(self.arc) - 1)
            target = self.path[ahead]
            bearing = np.arctan2(target[:, 1] - poses[:, 1], target[:, 0] - poses[:, 0])
            self.error_rad = np.abs((bearing - poses[:, 2] + np.pi) % (2 * np.pi) - np.pi)
            ok &= self.error_rad <= ALIGN_RAD
        if ok.any():
            index = np.flatnonzero(ok)
            s = np.arange(0, int(np.ceil(FREE_AHEAD_M / SWEEP_STEP_M)) + 1) * SWEEP_STEP_M
            p = poses[index]
            ahead = np.stack([p[:, None, 0] + np.cos(p[:, None, 2]) * s, p[:, None, 1] + np.sin(p[:, None, 2]) * s,
                              np.broadcast_to(p[:, None, 2], (p.shape[0], s.size))], axis=-1)
            clear = self.checker.clearance_m(ahead.reshape(-1, 3))[0].reshape(p.shape[0], -1).min(axis=1)
            ok[index] = clear >= RELEASE_CLEAR_M
        return ok


def _motions(poses: np.ndarray, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """(F, 3) -> the swept poses (F, 4, samples, 3) of each pose's four motions (turn left, turn
    right, forward, back) and the heading steps (4,) they add to the lattice index."""
    f = np.linspace(0.0, 1.0, samples + 1)[1:]
    x, y, yaw = (poses[:, i, None, None] for i in range(3))
    turn = np.array([ROTATE_STEP_RAD, -ROTATE_STEP_RAD, 0.0, 0.0])[None, :, None] * f
    move = np.array([0.0, 0.0, MOVE_STEP_M, -MOVE_STEP_M])[None, :, None] * f
    swept = np.stack(np.broadcast_arrays(x + np.cos(yaw) * move, y + np.sin(yaw) * move, yaw + turn), axis=-1)
    return swept, np.array([1, -1, 0, 0])


def plan_escape(checker: FootprintChecker, release: ReleaseTest, start_pose: np.ndarray) -> Escape:
    """The manoeuvre from `start_pose` (x, y, yaw) with the fewest motions (see the module). Raises
    StartTrapped (naming the pose and why) where the footprint overlaps an obstacle or none is found."""
    start = np.asarray(start_pose, dtype=np.float64)
    clear0, nearest0 = checker.clearance_m(start[None])
    if clear0[0] <= 0.0:
        cx, cy = nearest0[0]
        raise StartTrapped(f"{_where(start)}: the robot's footprint there overlaps the obstacle cell at ({cx:.2f}, {cy:.2f})")
    if release(start[None])[0]:
        return Escape(start[None], (), float(clear0[0]))
    samples = int(np.ceil(max(checker.circumscribed_m * ROTATE_STEP_RAD, MOVE_STEP_M) / SWEEP_STEP_M))
    need_m = ESCAPE_MARGIN_M + 0.5 * SWEEP_STEP_M  # a point between two checked poses is within half a step of one
    n_heading = int(round(2 * np.pi / ROTATE_STEP_RAD))
    poses, heading, parent, sweep_min = [start[None]], [np.array([0])], [np.array([-1])], [clear0]
    frontier = np.array([0])
    seen = _keys(start[None, :2], np.array([0]), start, n_heading)
    count = 1
    for _ in range(MAX_MOVES):  # one pass per motion count, all poses of the level at once
        all_poses, all_heading = np.concatenate(poses), np.concatenate(heading)
        swept, dk = _motions(all_poses[frontier], samples)
        end = swept[:, :, -1].reshape(-1, 3)
        k_end = ((all_heading[frontier][:, None] + dk) % n_heading).reshape(-1)
        keys = _keys(end[:, :2], k_end, start, n_heading)
        keys, first = np.unique(keys, return_index=True)
        fresh = ~np.isin(keys, seen) & (np.hypot(*(end[first, :2] - start[:2]).T) <= REACH_M)
        cand = first[fresh]
        if cand.size == 0:
            break
        clear = checker.clearance_m(swept.reshape(-1, samples, 3)[cand].reshape(-1, 3))[0].reshape(cand.size, samples).min(axis=1)
        ok = clear >= need_m
        cand, clear = cand[ok], clear[ok]
        if cand.size == 0:
            break
        seen = np.union1d(seen, keys[fresh][ok])
        new_poses = end[cand]
        new_poses[:, 2] = start[2] + k_end[cand] * ROTATE_STEP_RAD
        from_index = frontier[cand // 4]
        done = release(new_poses)
        poses.append(new_poses)
        heading.append(k_end[cand])
        parent.append(from_index)
        sweep_min.append(np.minimum(clear, np.concatenate(sweep_min)[from_index]))
        frontier = count + np.arange(cand.size)
        count += cand.size
        if done.any():
            pick = int(np.flatnonzero(done)[np.argmin(release.error_rad[done])])
            return _escape(np.concatenate(poses), np.concatenate(parent), np.concatenate(sweep_min), frontier[pick])
    raise StartTrapped(
        f"{_where(start)}: boxed in: no turn on the spot or manoeuvre of turns and straight moves within "
        f"{REACH_M:.1f} m ({MAX_MOVES} moves) gets it out to face the path with {need_m:.2f} m clearance on the way "
        f"(turning on the spot needs {checker.circumscribed_m + need_m:.2f} m round the centre; the nearest "
        f"obstacle cell is {checker.centre_distance_m(start):.2f} m from it)")


def _keys(xy: np.ndarray, k: np.ndarray, start: np.ndarray, n_heading: int) -> np.ndarray:
    """One int64 per (position bin, heading index) within the search's reach of the start."""
    span = int(np.ceil(REACH_M / BIN_M)) + 2
    b = np.round((xy - start[:2]) / BIN_M).astype(np.int64) + span
    return (b[:, 0] * (2 * span + 1) + b[:, 1]) * n_heading + k


def _escape(poses: np.ndarray, parent: np.ndarray, sweep_min: np.ndarray, leaf: int) -> Escape:
    """The chain of search poses ending at `leaf`, its runs of like motions joined into segments
    (turns of at most 90 deg, so that the driver's shortest way round is the way that was checked)."""
    chain = [leaf]
    while parent[chain[-1]] >= 0:  # the chain's length, at most MAX_MOVES
        chain.append(int(parent[chain[-1]]))
    p = poses[chain[::-1]]
    dyaw = (np.diff(p[:, 2]) + np.pi) % (2 * np.pi) - np.pi
    along = np.cos(p[:-1, 2]) * np.diff(p[:, 0]) + np.sin(p[:-1, 2]) * np.diff(p[:, 1])
    motion = np.where(np.abs(dyaw) > 1e-9, 2 * np.sign(dyaw), np.sign(along))  # +-2 turns, +-1 moves
    change = np.r_[True, motion[1:] != motion[:-1]]
    run_start = np.maximum.accumulate(np.where(change, np.arange(motion.size), 0))
    per_turn = int(np.floor(0.5 * np.pi / ROTATE_STEP_RAD + 1e-9))
    last = np.r_[change[1:], True] | ((np.abs(motion) == 2) & ((np.arange(motion.size) - run_start + 1) % per_turn == 0))
    ends = np.r_[0, np.flatnonzero(last) + 1]
    kinds = tuple("turn" if abs(m) == 2 else "move" for m in motion[last])
    return Escape(p[ends], kinds, float(sweep_min[leaf]))


class EscapeDriver:
    """Drives an Escape on the pose estimate: each turn to its heading, each move to its point along
    the heading (held), within the DWA's acceleration limits."""

    YAW_TOLERANCE_RAD = 0.02
    ALONG_TOLERANCE_M = 0.015
    TURN_RADPS = 0.6
    MOVE_MPS = 0.25

    def __init__(self, escape: Escape, dwa: DwaConfig, t_s: float = 0.0):
        self.escape, self.dwa = escape, dwa
        self.segment = 0
        # Three times the drive at full speed, and some: slip or a lost estimate must not hold it forever.
        figures = escape.summary()
        self.deadline_s = t_s + 5.0 + 3.0 * (figures["moved_m"] / self.MOVE_MPS + np.radians(figures["turned_deg"]) / self.TURN_RADPS)

    @property
    def done(self) -> bool:
        return self.segment >= len(self.escape.kinds)

    def command(self, pose: np.ndarray, velocity, t_s: float = 0.0) -> tuple[float, float] | None:
        """(v m/s, omega rad/s) for the estimate `pose` (3,) and the measured (v, omega) at t_s (s);
        None once done, or past its deadline."""
        cfg, dt = self.dwa, self.dwa.control_period_s
        if t_s > self.deadline_s:
            self.segment = len(self.escape.kinds)
        v0, w0 = float(velocity[0]), float(velocity[1])
        while not self.done:
            target = self.escape.poses[self.segment + 1]
            yaw_err = float((target[2] - pose[2] + np.pi) % (2 * np.pi) - np.pi)
            if self.escape.kinds[self.segment] == "turn":
                if abs(yaw_err) < self.YAW_TOLERANCE_RAD and abs(w0) < 0.05:
                    self.segment += 1
                    continue
                w = np.sign(yaw_err) * min(self.TURN_RADPS, np.sqrt(2 * 0.6 * cfg.alpha_accel_radps2 * abs(yaw_err)),
                                           max(1.5 * abs(yaw_err), 0.05))
                v = 0.0
            else:
                along = float(np.cos(target[2]) * (target[0] - pose[0]) + np.sin(target[2]) * (target[1] - pose[1]))
                if abs(along) < self.ALONG_TOLERANCE_M and abs(v0) < 0.05:
                    self.segment += 1
                    continue
                v = np.sign(along) * min(self.MOVE_MPS, np.sqrt(2 * 0.6 * cfg.accel_mps2 * abs(along)),
                                         max(2.0 * abs(along), 0.03))
                w = float(np.clip(2.0 * yaw_err, -0.2, 0.2))  # hold the heading
            v = float(np.clip(v, v0 - cfg.accel_mps2 * dt, v0 + cfg.accel_mps2 * dt))
            w = float(np.clip(w, w0 - cfg.alpha_accel_radps2 * dt, w0 + cfg.alpha_accel_radps2 * dt))
            return v, w
        return None
