"""The particle filter's pose estimate: the heaviest cluster's mean after each sensor update,
carried by odometry in between, and whether to trust it (explained beams, short/long-term
likelihood, cluster weight and spread; while searching, a cluster that held over driving, or
since a loss while tracking the tracked place that kept the weight).
Once converged, it is refined against the map with the whole scan."""

from __future__ import annotations

import numpy as np

from slam.beam_scan import BeamScan, select_beams
from slam.config import AmclConfig
from slam.motion_model import compose, relative, wrap_angle
from slam.pose_clusters import ClusterStats, best_cluster
from slam.scan_refinement import refine_pose
from slam.sensor_model import LikelihoodField


class EstimateTracker:
    """pose (3,) x, y, yaw of base_link in the map at odometry pose `odom` (3,), its covariance
    (3, 3), and the judgement of it: converged, lost, searching."""

    def __init__(self, config: AmclConfig, field: LikelihoodField):
        self.config = config
        self.field = field
        self.pose: np.ndarray | None = None
        self.odom: np.ndarray | None = None
        self.covariance = np.zeros((3, 3))
        self.converged = False
        self.lost = False
        self.searching = False            # global localisation or lost: random poses until converged
        self._held_m = 0.0                # driving over which the best cluster has held while searching
        self._tracked_place = False       # searching since a loss while tracking, the best cluster still there
        self._was_converged = False       # since the start: a tracked place to come back to
        self.explained_fraction = 0.0     # of the last scan's beams at the estimate
        self._explained_slow = 1.0        # its long-term level, from "a good map explains every beam"
        self.cluster_weight = 0.0         # share of the weight in the best cluster
        self.refined_shift_m = 0.0        # how far the last refinement moved the cluster mean

    def start(self, particles: np.ndarray, weights: np.ndarray) -> None:
        """The estimate of a new particle set, before any odometry."""
        stats = best_cluster(particles, weights, self.config.kld_bin_m, self.config.kld_bin_rad)
        self.pose, self.covariance = stats.mean, stats.covariance
        self.cluster_weight = stats.weight

    def at(self, odom: np.ndarray) -> np.ndarray:
        """The pose (3,) at odometry pose `odom`: the estimate carried by odometry since."""
        return compose(self.pose, relative(self.odom, odom))

    def update(self, particles: np.ndarray, weights: np.ndarray, hits_base: np.ndarray, odom: np.ndarray,
               likelihood_ratio: float) -> None:
        """The estimate from the weighted particles (M, 3), (M,) just updated with a scan whose
        end points in base_link are hits_base (K, 2), at odometry pose `odom`, and its judgement."""
        cfg = self.config
        searching = self.searching
        moved = relative(self.odom, odom)   # since the last estimate
        held_before = compose(self.pose, moved) if searching else None
        step_m = float(np.hypot(*moved[:2]))
        stats = best_cluster(particles, weights, cfg.kld_bin_m, cfg.kld_bin_rad)
        self.pose, self.covariance, self.odom = stats.mean, stats.covariance, odom
        self.cluster_weight = stats.weight
        self.explained_fraction = self.field.explained_fraction(stats.mean, hits_base, cfg.explained_dist_m)
        self._judge(stats, likelihood_ratio, searching, held_before, step_m)

    def _judge(self, stats: ClusterStats, likelihood_ratio: float, searching: bool,
               held_before: np.ndarray | None, step_m: float) -> None:
        cfg = self.config
        lost_now = bool(self.explained_fraction < cfg.lost_explained_fraction
                        or likelihood_ratio < cfg.lost_likelihood_ratio)
        spread_m = float(np.sqrt(stats.covariance[0, 0] + stats.covariance[1, 1]))
        # A look-alike place explains most beams too, but fewer than the place the filter knew.
        self._explained_slow += cfg.recovery_alpha_slow * (self.explained_fraction - self._explained_slow)
        explained_enough = self.explained_fraction >= cfg.converged_explained_fraction * self._explained_slow
        self._held_m = self._held_distance(searching, held_before, stats.mean, step_m)
        # A search since a loss while tracking that the tracked place survives (the best cluster
        # where odometry carried it, holding the weight against the scan-ranked random poses) was
        # a stretch of scans the map explains less well (returns off the map), not another place:
        # trusted again once the likelihood is back, without driving (a turn on the spot has none).
        if not searching:
            self._tracked_place = lost_now and self._was_converged
        confirmed = (searching and self._tracked_place) \
            or (explained_enough and (not searching or self._held_m >= cfg.search_confirm_m))
        self.converged = bool(not lost_now and confirmed
                              and stats.weight >= cfg.converged_cluster_weight and spread_m <= cfg.converged_std_m)
        self._was_converged |= self.converged
        # Searching (globally, or since the filter got lost) until it converges; the pose is not
        # to be trusted all that time.
        self.searching = (searching or lost_now) and not self.converged
        self.lost = lost_now or self.searching

    def _held_distance(self, searching: bool, predicted: np.ndarray | None, best: np.ndarray, step_m: float) -> float:
        """Driving over which the best cluster has stayed where odometry carried the last one (a
        jump to another place starts the count again, and leaves the tracked place); 0 while tracking."""
        if not searching:
            return 0.0
        cfg = self.config
        jumped = (np.hypot(*(best[:2] - predicted[:2])) > 2.0 * cfg.kld_bin_m
                  or abs(wrap_angle(best[2] - predicted[2])) > 3.0 * cfg.kld_bin_rad)
        self._tracked_place &= not jumped
        return 0.0 if jumped else self._held_m + step_m

    def refine(self, scan: BeamScan) -> None:
        """The estimate moved onto the map by the whole scan (slam.scan_refinement). Only the
        reported pose moves, not the particles: a refinement caught by a look-alike place lasts
        until the next sensor update."""
        cfg = self.config
        beams = select_beams(scan, cfg, cfg.refine_max_beams)
        refined = refine_pose(self.field, self.pose, beams.hits, self.covariance,
                              cfg.refine_sigma_m, cfg.refine_outlier_m)
        if refined is not None:
            self.refined_shift_m = float(np.hypot(*(refined[:2] - self.pose[:2])))
            self.pose = refined
