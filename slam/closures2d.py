"""Loop closures of 2D SLAM: candidates by radius search, verification by correlative matching
against the old submap, and a consistency check before a closure enters the graph.

A closure (i, j, T_i_j) says where keyframe j (recent) lies relative to keyframe i (old). Its
correction is the move it asks of the current pose in the world: T_world_j(matched) *
T_world_j(estimate)^-1. It is consistent when that move is small (the graph already agrees) or
when another recent closure asks for the same move (the front end is locally accurate, so two
true closures a few keyframes apart ask for the same correction; false ones rarely agree).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.pose2d import between, compose, wrap_rad
from slam.scan_matcher2d import correlative_match
from slam.scan_refine2d import refine_pose
from slam.slam2d_config import Slam2dConfig
from slam.submap2d import Submap

INLIER_DISTANCE_M = 0.1
LOOSE_PRIOR_SIGMA = np.array([10.0, 10.0, 3.0])  # metres, metres, rad: no prior in effect


@dataclass
class Closure:
    """old / new : keyframe indices; measured_xyt : T_old_new (3,); score, inlier_share, rms_m :
    the verification's figures; correction_xyt : the world move it asks of the new keyframe;
    status : accepted / rejected; reason : why rejected."""

    old: int
    new: int
    measured_xyt: np.ndarray
    score: float
    inlier_share: float
    rms_m: float
    correction_xyt: np.ndarray
    information: np.ndarray
    status: str = "pending"
    reason: str = ""


def search_radius_m(cfg: Slam2dConfig, travelled_since_closure_m: float) -> float:
    return min(cfg.loop_max_radius_m, cfg.loop_radius_m + cfg.loop_radius_per_m * travelled_since_closure_m)


def nearest_candidate(poses_xyt: np.ndarray, new: int, radius_m: float, min_gap: int) -> int:
    """The old keyframe (index < new - min_gap) nearest to `new` within radius_m, or -1."""
    old = new - min_gap
    if old <= 0:
        return -1
    d = np.linalg.norm(poses_xyt[:old, :2] - poses_xyt[new, :2], axis=1)
    k = int(np.argmin(d))
    return k if d[k] <= radius_m else -1


def verify(submap: Submap, query_xy: np.ndarray, poses_xyt: np.ndarray, old: int, new: int, radius_m: float,
           cfg: Slam2dConfig) -> Closure:
    """Match the query points (M, 2, frame of keyframe `new`) against the old submap around the
    current estimate of `new`; the closure carries its figures and, when a test fails, the reason."""
    guess = poses_xyt[new]
    pose, score = correlative_match(submap.field, query_xy, guess, radius_m, cfg.loop_window_rad,
                                    cfg.angle_step_rad, cfg.loop_min_score)
    if score < 0:
        return Closure(old, new, np.zeros(3), 0.0, 0.0, 0.0, np.zeros(3), np.zeros((3, 3)), "rejected",
                       f"score below {cfg.loop_min_score}")
    fit = refine_pose(submap.points, query_xy, pose, pose, LOOSE_PRIOR_SIGMA, max_distance_m=0.3)
    fit = refine_pose(submap.points, query_xy, fit.pose_xyt, fit.pose_xyt, LOOSE_PRIOR_SIGMA,
                      max_distance_m=INLIER_DISTANCE_M)
    correction = compose(fit.pose_xyt, between(guess, np.zeros(3)))
    closure = Closure(old, new, between(poses_xyt[old], fit.pose_xyt), score, fit.inlier_share, fit.rms_m,
                      correction, _closure_information(fit.information, cfg))
    if fit.inlier_share < cfg.loop_min_inliers:
        closure.status, closure.reason = "rejected", f"inliers {fit.inlier_share:.2f} < {cfg.loop_min_inliers}"
    return closure


def _closure_information(H: np.ndarray, cfg: Slam2dConfig) -> np.ndarray:
    """The match's information with the floor sigmas' covariance added: errors common to all the
    points (a submap's own placement) do not show in the match's residuals."""
    floor = np.diag([cfg.loop_sigma_m ** 2, cfg.loop_sigma_m ** 2, cfg.loop_sigma_rad ** 2])
    try:
        cov = np.linalg.inv(H) + floor
    except np.linalg.LinAlgError:
        cov = floor * 100.0
    return np.linalg.inv(cov)


def agrees(a_xyt: np.ndarray, b_xyt: np.ndarray, at_xyt: np.ndarray, cfg: Slam2dConfig) -> bool:
    """Whether corrections a and b (3,) move the pose `at_xyt` to within the consistency bounds
    of each other (compared where they act: a rotation moves far-away points more)."""
    d = between(compose(a_xyt, at_xyt), compose(b_xyt, at_xyt))
    return bool(np.hypot(d[0], d[1]) <= cfg.consistency_m and abs(wrap_rad(d[2])) <= cfg.consistency_rad)


def select_consistent(pending: list[Closure], fresh: Closure, at_xyt: np.ndarray, cfg: Slam2dConfig) -> list[Closure]:
    """The closures to accept now: `fresh` when its correction of the pose `at_xyt` is small, or
    `fresh` with every pending closure whose correction agrees with its own; else none."""
    if agrees(fresh.correction_xyt, np.zeros(3), at_xyt, cfg):
        return [fresh]
    partners = [c for c in pending if agrees(c.correction_xyt, fresh.correction_xyt, at_xyt, cfg)]
    return [*partners, fresh] if partners else []
