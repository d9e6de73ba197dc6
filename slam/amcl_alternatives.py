"""Another place that explains the scans clearly better than the estimate: a start one orchard alley
over, or a convergence onto a look-alike place, which the likelihood trend cannot see (the scans
fit there too, consistently, only worse).

Every alternatives_interval sensor updates while tracking, scan-ranked free-space poses (global
relocalisation's candidates, drawn from a stream of their own so that the filter's draws stay as
they were) join a small pool of hypotheses. Each hypothesis is carried by odometry, refined onto
the map with the scan (slam.scan_refinement) and scored with the same beams as the estimate, whose
refinement is scored alike: mean log-likelihood per beam in the likelihood field. One that beats
the estimate by alternatives_margin on every check over alternatives_confirm_m of driving is where
the filter restarts its particles.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from slam.amcl_start import FreeSpace
from slam.config import AmclConfig
from slam.motion_model import compose, relative, wrap_angle
from slam.scan_refinement import refine_poses
from slam.sensor_model import LikelihoodField

COARSE_BEAMS = 30   # a coarse look at the scan is enough to rank the candidates (as recovery does)
FRESH_CANDIDATES = 3   # join the pool at each check
CHECK_BEAMS = 120   # and 120 beams tell the places apart once refined (0.9-1.5 per beam, one alley over)


class Relocalisation(NamedTuple):
    """A hypothesis that held: where the filter was and where it restarts."""
    stamp_ns: int
    from_pose: np.ndarray     # (3,) x_m, y_m, yaw_rad: the estimate it replaces
    to_pose: np.ndarray       # (3,) the hypothesis, refined on the scan
    gain_per_beam: float      # its mean log-likelihood per beam minus the estimate's, last check
    held_m: float             # driving over which it beat the estimate by the margin


def _distinct(poses: np.ndarray, order: np.ndarray, bin_m: float, bin_rad: float, count: int) -> list[int]:
    """Up to `count` indices of `poses` (N, 3), taken in `order`, none within bin_m and bin_rad of
    one taken before."""
    kept: list[int] = []
    for i in order:
        if len(kept) == count:
            break
        if kept:
            other = poses[kept]
            near = (np.hypot(*(other[:, :2] - poses[i, :2]).T) < bin_m) \
                & (np.abs(wrap_angle(other[:, 2] - poses[i, 2])) < bin_rad)
            if near.any():
                continue
        kept.append(int(i))
    return kept


class AlternativeCheck:
    """The pool of hypotheses (P, 3) x, y, yaw in the map, at odometry pose `odom`, with the
    driving (P,) over which each has beaten the estimate."""

    def __init__(self, config: AmclConfig, free_space: FreeSpace, field: LikelihoodField):
        self.config = config
        self.free_space = free_space
        self.field = field
        self._rng = np.random.default_rng([config.seed, 1])
        self.reset()

    def reset(self) -> None:
        self.poses = np.zeros((0, 3))
        self.held_m = np.zeros(0)
        self.odom: np.ndarray | None = None
        self._updates = 0

    def due(self) -> bool:
        """Counts a sensor update while tracking; whether it is one to check."""
        self._updates += 1
        return self._updates % self.config.alternatives_interval == 0

    def step(self, estimate: np.ndarray, odom: np.ndarray, hits_base: np.ndarray,
             stamp_ns: int) -> Relocalisation | None:
        """At a due sensor update: the estimate (3,) at odometry pose `odom` (3,), the scan's end
        points hits_base (K, 2) in base_link (CHECK_BEAMS of them). A Relocalisation once a
        hypothesis held."""
        cfg = self.config
        if len(hits_base) < 10:
            return None
        # 1. The pool carried by odometry since the last check.
        step_m = 0.0
        if self.odom is not None and len(self.poses):
            moved = relative(self.odom, odom)
            step_m = float(np.hypot(moved[0], moved[1]))
            self.poses = compose(self.poses, np.broadcast_to(moved, self.poses.shape))
        self.odom = odom
        # 2. New candidates ranked on the scan, away from the estimate, join the pool.
        fresh = self._candidates(estimate, hits_base)
        poses = np.concatenate([self.poses, fresh])
        held = np.concatenate([self.held_m, np.zeros(len(fresh))])
        credit = np.concatenate([np.full(len(self.poses), step_m), np.zeros(len(fresh))])   # driving seen
        # 3. Every hypothesis and the estimate refined onto the map, scored on the same beams.
        prior = np.diag([cfg.initial_cov_xx, cfg.initial_cov_yy, cfg.initial_cov_aa])
        refined = refine_poses(self.field, np.vstack([estimate, poses]), hits_base, prior, cfg.refine_sigma_m,
                               cfg.refine_outlier_m)
        sum_log, _ = self.field.beam_sums(refined, hits_base, cubes=False)
        gain = (sum_log[1:] - sum_log[0]) / len(hits_base)
        poses = refined[1:]
        # 4. Keep the best distinct hypotheses that are not the estimate itself; a merged one keeps
        #    the longest record; the record grows while the hypothesis beats the estimate.
        away = np.hypot(*(poses[:, :2] - refined[0, :2]).T) >= cfg.alternatives_min_distance_m
        order = [i for i in np.argsort(-gain) if away[i]]
        kept = _distinct(poses, np.asarray(order, dtype=np.intp), cfg.kld_bin_m, cfg.kld_bin_rad,
                         cfg.alternatives_pool)
        for i in kept:   # the merged neighbours' records
            near = (np.hypot(*(poses[:, :2] - poses[i, :2]).T) < cfg.kld_bin_m) \
                & (np.abs(wrap_angle(poses[:, 2] - poses[i, 2])) < cfg.kld_bin_rad)
            held[i], credit[i] = held[near].max(), credit[near].max()
        # A record grows while the hypothesis beats the estimate by the margin and no other
        # hypothesis beats it so (a mirrored block explains a scan better than the wrong alley).
        leading = (gain >= cfg.alternatives_margin) & (gain >= gain[kept].max() - cfg.alternatives_margin) \
            if kept else np.zeros(len(gain), bool)
        held = np.where(leading, held + credit, 0.0)
        self.poses, self.held_m = poses[kept], held[kept]
        gain = gain[kept]
        if not len(kept):
            return None
        best = int(np.argmax(self.held_m))
        if gain[best] < cfg.alternatives_margin or self.held_m[best] < cfg.alternatives_confirm_m:
            return None
        return Relocalisation(int(stamp_ns), refined[0].copy(), self.poses[best].copy(), float(gain[best]),
                              float(self.held_m[best]))

    def _candidates(self, estimate: np.ndarray, hits_base: np.ndarray) -> np.ndarray:
        """The best distinct of alternatives_candidates free-space poses by a coarse look at the
        scan, none within alternatives_min_distance_m of the estimate."""
        cfg = self.config
        candidates = self.free_space.random_poses(cfg.alternatives_candidates, self._rng)
        # Half keep the estimate's heading, roughly: a wrong start or convergence is mostly a shift
        # (along the rows' direction), and a heading in the scan's basin is 36x likelier so.
        half = len(candidates) // 2
        candidates[:half, 2] = wrap_angle(estimate[2] + np.sqrt(cfg.initial_cov_aa) * self._rng.standard_normal(half))
        away = np.hypot(*(candidates[:, :2] - estimate[:2]).T) >= cfg.alternatives_min_distance_m
        candidates = candidates[away]
        stride = max(1, len(hits_base) // COARSE_BEAMS)
        sum_log, _ = self.field.beam_sums(candidates, hits_base[::stride], cubes=False)
        top = np.argsort(-sum_log)[:8 * cfg.alternatives_pool]
        return candidates[_distinct(candidates, top, cfg.kld_bin_m, cfg.kld_bin_rad, FRESH_CANDIDATES)]


def relocalisation_figures(relocalisations, first_ns: int) -> list[dict]:
    """Each restart of the filter at a place that explained the scans clearly better: when (seconds
    after the first scan), from where to where, how far, by how much per beam."""
    return [{"at_s": (r.stamp_ns - first_ns) * 1e-9, "from": [float(v) for v in r.from_pose],
             "to": [float(v) for v in r.to_pose], "moved_m": float(np.hypot(*(r.to_pose[:2] - r.from_pose[:2]))),
             "gain_per_beam": r.gain_per_beam, "held_m": r.held_m} for r in relocalisations]


def relocalised_message(figures: dict) -> str:
    """The one line of a relocalisation (an item of relocalisation_figures)."""
    x, y, yaw = figures["to"]
    return (f"at {figures['at_s']:.1f} s the scans fit a place {figures['moved_m']:.2f} m from the tracked pose "
            f"clearly better ({figures['gain_per_beam']:.2f} more log-likelihood per beam over "
            f"{figures['held_m']:.1f} m of driving): relocalised to ({x:.2f}, {y:.2f}, {yaw:.2f})")
