"""AMCL: Monte Carlo localisation on an occupancy grid (Nav2's nav2_amcl, vectorised).

Each `update` (1) predicts every particle with the odometry since the last prediction once the
robot has moved update_min_d / update_min_a (the gate decides when the sensor update is due; the
motion below it is kept, not lost), (2) weights them with the laser when a scan is due, (3) takes
the pose from the heaviest cluster and judges it (explained beams, short/long-term likelihood,
cluster weight) and, once converged, refines it against the map with the whole scan, (4)
resamples (selectively when so configured) with a KLD-adaptive count, injecting scan-ranked
random free-space poses when the short-term likelihood falls below the long-term one, or while
searching (global start, lost) until converged (augmented MCL). Between sensor updates the pose
is the last estimate composed with odometry.

While searching, look-alike places are kept in play: a global start spreads global_particles
(KLD-adaptive down to max_particles), each scan's likelihood is tempered so that it cannot
collapse the cloud onto the first place that explains it, and the best cluster is trusted only
once it has held over search_confirm_m of driving.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from datasets.records import LaserScan2D, OccupancyGrid
from slam import errors
from slam.config import AmclConfig
from slam.motion_model import compose, inverse, relative, sample_motion, wrap_angle
from slam.pose_clusters import ClusterStats, best_cluster, weighted_pose_stats
from slam.resampling import kld_sample_count, low_variance_indices, tempering_exponent
from slam.scan_refinement import refine_pose
from slam.sensor_model import BeamModel, LikelihoodField, free_mask, occupied_mask


class BeamScan(NamedTuple):
    """One planar scan for the sensor model."""
    stamp_ns: int
    ranges_m: np.ndarray      # (N,) float, inf/nan = no return
    angles_rad: np.ndarray    # (N,) beam angles in the sensor frame
    sensor_pose: np.ndarray   # (3,) x_m, y_m, yaw_rad of the sensor in base_link
    range_min_m: float
    range_max_m: float


def beam_scan_from_laser(scan: LaserScan2D, T_base_sensor: np.ndarray) -> BeamScan:
    """A LaserScan2D seen from a sensor mounted at T_base_sensor (4, 4); a tilted or upside-down
    mount is projected onto the base plane."""
    T = np.asarray(T_base_sensor, dtype=np.float64)
    angles = scan.angles_rad
    directions = T[:3, :3] @ np.stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
    yaw = float(np.arctan2(T[1, 0], T[0, 0]))
    horizontal = np.hypot(directions[0], directions[1])
    return BeamScan(int(scan.stamp_ns), scan.ranges_m * horizontal,
                    wrap_angle(np.arctan2(directions[1], directions[0]) - yaw),
                    np.array([T[0, 3], T[1, 3], yaw]), float(scan.range_min_m), float(scan.range_max_m))


@dataclass(frozen=True)
class PoseEstimate:
    stamp_ns: int
    pose: np.ndarray          # (3,) x_m, y_m, yaw_rad of base_link in the map frame
    covariance: np.ndarray    # (3, 3) over (x, y, yaw)
    map_to_odom: np.ndarray   # (3,) x, y, yaw of T_map_odom
    n_particles: int
    updated: bool             # True when this call ran the sensor update
    converged: bool           # the filter believes it is localised (not just small covariance)
    lost: bool                # short-term likelihood collapsed / diverged: do not trust `pose`


def _pose_text(pose) -> str:
    return f"({pose[0]:.3f}, {pose[1]:.3f}, {pose[2]:.3f})"


class ParticleFilter:
    """Localise base_link in the map of `grid` from odometry and planar scans."""

    def __init__(self, grid: OccupancyGrid, config: AmclConfig | None = None):
        self.config = config or AmclConfig()
        self.grid = grid
        self._rng = np.random.default_rng(self.config.seed)
        self._free_rc = np.argwhere(free_mask(grid))
        self._occupied = occupied_mask(grid)
        cfg = self.config
        range_max = cfg.laser_max_range if cfg.laser_max_range > 0 else 100.0
        self._field = LikelihoodField(grid, cfg.z_hit, cfg.z_rand, cfg.sigma_hit,
                                      cfg.laser_likelihood_max_dist, range_max)
        self._beam_model = None
        self._particles: np.ndarray | None = None
        self._weights: np.ndarray | None = None
        self._resample_hits: np.ndarray | None = None   # a resampling left for `finish_update`
        self._reset_tracking()

    # -- state ------------------------------------------------------------------------------
    def _reset_tracking(self) -> None:
        self._odom_anchor = None          # odometry at the last prediction
        self._odom_last = None            # odometry of the last call
        self._estimate = None             # (3,) pose at _estimate_odom
        self._estimate_odom = None
        self._covariance = np.zeros((3, 3))
        self._sensor_pending = True       # the next scan runs the sensor update
        self._w_slow = self._w_fast = 0.0
        self._updates = 0
        self._converged = False
        self._lost = False
        self._searching = False           # global localisation or lost: random poses until converged
        self._held_m = 0.0                # driving over which the best cluster has held while searching
        self.explained_fraction = 0.0     # of the last scan's beams at the estimate
        self._explained_slow = 1.0        # its long-term level, from "a good map explains every beam"
        self.cluster_weight = 0.0         # share of the weight in the best cluster
        self.likelihood_ratio = 1.0       # short-term / long-term per-beam likelihood
        self.refined_shift_m = 0.0        # how far the last refinement moved the cluster mean

    @property
    def particles(self) -> np.ndarray:
        """(M, 3) x, y, yaw in the map frame, at the last odometry pose given (the motion since
        the last prediction applied without noise)."""
        self.finish_update()
        particles = self._require_particles()
        if self._odom_anchor is None or np.array_equal(self._odom_anchor, self._odom_last):
            return particles
        step = relative(self._odom_anchor, self._odom_last)
        return compose(particles, np.broadcast_to(step, particles.shape))

    @property
    def weights(self) -> np.ndarray:
        """(M,) normalised weights."""
        self.finish_update()
        self._require_particles()
        return self._weights

    def _require_particles(self) -> np.ndarray:
        if self._particles is None:
            raise errors.NotInitialisedError(
                "the particle filter has no particles: call set_initial_pose or set_global first")
        return self._particles

    def _set_particles(self, particles: np.ndarray) -> None:
        self.finish_update()   # its random draws come first, as without the deferral
        self._particles = particles
        self._weights = np.full(len(particles), 1.0 / len(particles))
        self._reset_tracking()
        stats = best_cluster(particles, self._weights, self.config.kld_bin_m, self.config.kld_bin_rad)
        self._estimate, self._covariance = stats.mean, stats.covariance
        self.cluster_weight = stats.weight

    def set_initial_pose(self, pose: np.ndarray, covariance: np.ndarray | None = None) -> None:
        """Particles (max_particles) drawn around pose (3,) with covariance (3, 3) over x, y, yaw
        (default: initial_cov_xx/yy/aa)."""
        pose = np.asarray(pose, dtype=np.float64).reshape(-1)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise errors.LocalisationError(f"initial pose must be three finite numbers x, y, yaw, got {pose}")
        rc = self.grid.world_to_grid(pose[:2])
        if not self.grid.inside(rc):
            (x0, y0), (h, w) = self.grid.origin_xy, self.grid.shape
            res = self.grid.resolution_m
            raise errors.PoseOutsideMapError(
                f"initial pose {_pose_text(pose)} lies outside the map "
                f"(x {x0:.2f}..{x0 + w * res:.2f} m, y {y0:.2f}..{y0 + h * res:.2f} m)")
        if self._occupied[rc[0], rc[1]]:
            raise errors.PoseInObstacleError(
                f"initial pose {_pose_text(pose)} lies inside an obstacle (map cell row {rc[0]}, col {rc[1]})")
        cfg = self.config
        if covariance is None:
            covariance = np.diag([cfg.initial_cov_xx, cfg.initial_cov_yy, cfg.initial_cov_aa])
        covariance = np.asarray(covariance, dtype=np.float64)
        if covariance.shape != (3, 3) or not np.all(np.isfinite(covariance)) \
                or not np.allclose(covariance, covariance.T) or np.linalg.eigvalsh(covariance).min() < -1e-12:
            raise errors.LocalisationError("initial covariance must be a symmetric positive semi-definite 3x3 matrix")
        vals, vecs = np.linalg.eigh(covariance)
        noise = self._rng.standard_normal((cfg.max_particles, 3)) * np.sqrt(np.maximum(vals, 0.0))
        particles = pose + noise @ vecs.T
        particles[:, 2] = wrap_angle(particles[:, 2])
        self._set_particles(particles)

    def set_global(self) -> None:
        """global_particles (at least max_particles) spread uniformly over the map's free cells,
        with uniform yaw."""
        self._set_particles(self._random_poses(self._global_count()))
        self._searching = self._lost = True   # no pose to trust until the scans agree on one

    def _global_count(self) -> int:
        return max(self.config.global_particles, self.config.max_particles)

    def _random_poses(self, n: int) -> np.ndarray:
        if len(self._free_rc) == 0:
            raise errors.NoFreeSpaceError("the map has no free cell to spread particles over")
        rc = self._free_rc[self._rng.integers(0, len(self._free_rc), n)]
        xy = self.grid.grid_to_world(rc) + (self._rng.random((n, 2)) - 0.5) * self.grid.resolution_m
        return np.column_stack([xy, self._rng.uniform(-np.pi, np.pi, n)])

    # -- the filter step --------------------------------------------------------------------
    def update(self, odom_pose: np.ndarray, scan: BeamScan | None, stamp_ns: int,
               defer_resampling: bool = False) -> PoseEstimate:
        """Advance with the odometry pose (3,) of base_link at the scan's time and, when given and
        due, the scan. The first call anchors odometry (and runs the sensor update with a scan).

        defer_resampling : leave the resampling after the sensor update to `finish_update`, so that a
        caller can publish the estimate first (the estimate's n_particles is then the count before
        it). Anything that reads or changes the particles finishes it first: the filter runs as
        without the deferral, random draws included."""
        self.finish_update()
        self._require_particles()
        odom = np.asarray(odom_pose, dtype=np.float64).reshape(-1)
        if odom.shape != (3,) or not np.all(np.isfinite(odom)):
            raise errors.LocalisationError(f"odometry pose must be three finite numbers x, y, yaw, got {odom}")
        cfg = self.config
        if self._odom_anchor is None:
            self._odom_anchor, self._estimate_odom = odom, odom
        self._odom_last = odom
        # 1. Predict with the whole step since the last prediction (Nav2's model is for the
        #    accumulated step, not a sum of small noisy ones), once the robot moved enough or when
        #    a due scan needs the particles where it was taken.
        step = relative(self._odom_anchor, odom)
        moved = self._moved(step)
        self._sensor_pending |= moved
        if moved or (scan is not None and self._sensor_pending and np.any(step != 0.0)):
            self._particles = sample_motion(self._particles, self._odom_anchor, odom,
                                            (cfg.alpha1, cfg.alpha2, cfg.alpha3, cfg.alpha4, cfg.alpha5),
                                            cfg.robot_model_type, self._rng)
            self._odom_anchor = odom
        # 2-4. The sensor update, the estimate and resampling, when a scan is due.
        updated = self._sensor_update(scan, odom) if scan is not None and self._sensor_pending else False
        if not defer_resampling:
            self.finish_update()
        pose = compose(self._estimate, relative(self._estimate_odom, odom))
        return PoseEstimate(int(stamp_ns), pose, self._covariance.copy(), compose(pose, inverse(odom)),
                            len(self._particles), updated, self._converged, self._lost)

    def finish_update(self) -> None:
        """Run the resampling that `update(..., defer_resampling=True)` left, if any."""
        hits, self._resample_hits = self._resample_hits, None
        if hits is not None:
            self._resample(hits)

    @property
    def particle_count(self) -> int:
        """How many particles the filter holds, its resampling finished."""
        self.finish_update()
        return len(self._require_particles())

    def sensor_due(self, odom_pose: np.ndarray) -> bool:
        """Whether `update` at this odometry pose (3,) would use a scan: one is pending, or the robot
        has moved update_min_d / update_min_a since the last prediction. A caller may skip preparing
        (slicing, deskewing) a scan that would not be used; `update` with None then does the same."""
        if self._sensor_pending or self._odom_anchor is None:
            return True
        return self._moved(relative(self._odom_anchor, np.asarray(odom_pose, dtype=np.float64).reshape(-1)))

    def _moved(self, step: np.ndarray) -> bool:
        cfg = self.config
        return bool(np.hypot(step[0], step[1]) >= cfg.update_min_d or abs(step[2]) >= cfg.update_min_a)

    def _beams(self, scan: BeamScan, max_beams: int | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Selected beams (at most max_beams, default the config's): ranges (N,), angles (N,),
        end points in base (N, 2), the range cap."""
        cfg = self.config
        ranges = np.asarray(scan.ranges_m, dtype=np.float64)
        angles = np.asarray(scan.angles_rad, dtype=np.float64)
        if ranges.shape != angles.shape or ranges.ndim != 1:
            raise errors.LocalisationError(
                f"scan ranges {ranges.shape} and angles {angles.shape} must be two arrays of one length")
        range_min = max(scan.range_min_m, cfg.laser_min_range) if cfg.laser_min_range > 0 else scan.range_min_m
        range_max = min(scan.range_max_m, cfg.laser_max_range) if cfg.laser_max_range > 0 else scan.range_max_m
        with np.errstate(invalid="ignore"):
            if cfg.laser_model_type == "beam":  # no return is a max-range reading there
                usable = ~(ranges < range_min)
                ranges = np.where(np.isfinite(ranges), np.minimum(ranges, range_max), range_max)
            else:
                usable = (ranges >= range_min) & (ranges < range_max)
        index = np.flatnonzero(usable)
        max_beams = cfg.max_beams if max_beams is None else max_beams
        if len(index) > max_beams:
            index = index[np.round(np.linspace(0, len(index) - 1, max_beams)).astype(np.intp)]
        r, a = ranges[index], angles[index]
        # The sensor pose composed with each beam: compose's arithmetic, without its copies of the
        # sensor pose per beam and the yaw it would wrap for nothing.
        sx, sy, yaw = np.asarray(scan.sensor_pose, dtype=np.float64)
        c, s = np.cos(yaw), np.sin(yaw)
        dx, dy = r * np.cos(a), r * np.sin(a)
        ends = np.empty((len(r), 2))
        ends[:, 0], ends[:, 1] = sx + c * dx - s * dy, sy + s * dx + c * dy
        return r, a, ends, float(range_max)

    def _sensor_update(self, scan: BeamScan, odom: np.ndarray) -> bool:
        cfg = self.config
        ranges, angles, ends, range_max = self._beams(scan)
        if len(ranges) == 0:
            return False
        if abs(range_max - self._field.range_max_m) > 1e-9:
            self._field.set_range_max(range_max)
        # 2. Weight: log-weights over particles x beams, plus a per-beam quality for recovery.
        hits = ends[ranges < range_max]
        n_hits = len(hits)
        if n_hits:
            sum_log, sum_cubes = self._field.beam_sums(self._particles, hits,
                                                       cubes=cfg.laser_score == "sum_cubes")
            quality = np.exp(sum_log / n_hits)   # geometric mean per beam: any beam count compares
        else:
            sum_log = sum_cubes = quality = np.zeros(len(self._particles))
        if cfg.laser_model_type == "beam":
            if self._beam_model is None:
                self._beam_model = BeamModel(self.grid, cfg.z_hit, cfg.z_short, cfg.z_max, cfg.z_rand,
                                             cfg.sigma_hit, cfg.lambda_short)
            sum_log, sum_cubes = self._beam_model.beam_sums(self._particles, ranges, angles, scan.sensor_pose,
                                                            range_max)
        log_l = np.log1p(sum_cubes) if cfg.laser_score == "sum_cubes" else cfg.beam_exponent * sum_log
        log_prior = np.log(np.maximum(self._weights, 1e-300))
        if self._searching:   # keep the other places that explain the scan alive
            log_l = log_l * tempering_exponent(log_l, log_prior, cfg.search_min_ess_ratio)
        log_w = log_l + log_prior
        weights = np.exp(log_w - log_w.max())
        weights /= weights.sum()
        # The likelihood of what the filter believes: injected particles the scan rejects do not count.
        w_avg = float(weights @ quality)
        self._w_slow = w_avg if self._w_slow == 0.0 else self._w_slow + cfg.recovery_alpha_slow * (w_avg - self._w_slow)
        self._w_fast = w_avg if self._w_fast == 0.0 else self._w_fast + cfg.recovery_alpha_fast * (w_avg - self._w_fast)
        self.likelihood_ratio = self._w_fast / self._w_slow if self._w_slow > 0 else 1.0
        # 3. Pose of the heaviest cluster, and whether to trust it.
        searching = self._searching
        moved = relative(self._estimate_odom, odom)   # since the last estimate
        held_before = compose(self._estimate, moved) if searching else None
        step_m = float(np.hypot(*moved[:2]))
        stats = best_cluster(self._particles, weights, cfg.kld_bin_m, cfg.kld_bin_rad)
        self._estimate, self._covariance, self._estimate_odom = stats.mean, stats.covariance, odom
        self.cluster_weight = stats.weight
        self.explained_fraction = self._field.explained_fraction(stats.mean, hits, cfg.explained_dist_m)
        lost_now = bool(self.explained_fraction < cfg.lost_explained_fraction
                        or self.likelihood_ratio < cfg.lost_likelihood_ratio)
        spread_m = float(np.sqrt(stats.covariance[0, 0] + stats.covariance[1, 1]))
        # A look-alike place explains most beams too, but fewer than the place the filter knew.
        self._explained_slow += cfg.recovery_alpha_slow * (self.explained_fraction - self._explained_slow)
        explained_enough = self.explained_fraction >= cfg.converged_explained_fraction * self._explained_slow
        self._held_m = self._held_distance(searching, held_before, stats.mean, step_m)
        self._converged = bool(not lost_now and explained_enough
                               and stats.weight >= cfg.converged_cluster_weight and spread_m <= cfg.converged_std_m
                               and (not searching or self._held_m >= cfg.search_confirm_m))
        # Searching (globally, or since the filter got lost) until it converges; the pose is not
        # to be trusted all that time.
        self._searching = (searching or lost_now) and not self._converged
        self._lost = lost_now or self._searching
        if self._converged and cfg.refine_estimate:
            self._refine(scan)
        # 4. Resample (KLD count), part of it random poses while the likelihood collapses.
        self._updates += 1
        self._weights = weights
        if self._updates % cfg.resample_interval == 0 and self._resampling_due():
            self._resample_hits = hits
        self._sensor_pending = False
        return True

    def _held_distance(self, searching: bool, predicted: np.ndarray | None, best: np.ndarray, step_m: float) -> float:
        """Driving over which the best cluster has stayed where odometry carried the last one (a
        jump to another place starts the count again); 0 while tracking."""
        if not searching:
            return 0.0
        cfg = self.config
        jumped = (np.hypot(*(best[:2] - predicted[:2])) > 2.0 * cfg.kld_bin_m
                  or abs(wrap_angle(best[2] - predicted[2])) > 3.0 * cfg.kld_bin_rad)
        return 0.0 if jumped else self._held_m + step_m

    def _refine(self, scan: BeamScan) -> None:
        """The estimate moved onto the map by the whole scan (slam.scan_refinement). Only the
        reported pose moves, not the particles: a refinement caught by a look-alike place lasts
        until the next sensor update."""
        cfg = self.config
        ranges, _, ends, range_max = self._beams(scan, cfg.refine_max_beams)
        refined = refine_pose(self._field, self._estimate, ends[ranges < range_max], self._covariance,
                              cfg.refine_sigma_m, cfg.refine_outlier_m)
        if refined is not None:
            self.refined_shift_m = float(np.hypot(*(refined[:2] - self._estimate[:2])))
            self._estimate = refined

    def _resampling_due(self) -> bool:
        """Selective resampling: only once the weights have degenerated (effective sample size
        below resample_neff_ratio of the set), or while random poses are to be injected. Each
        resampling adds its own noise; a scan that barely tells the particles apart needs none."""
        cfg = self.config
        if self._searching or self.likelihood_ratio < cfg.recovery_trigger_ratio:
            return True
        n_eff = 1.0 / float(self._weights @ self._weights)
        return n_eff < cfg.resample_neff_ratio * len(self._weights)

    def _resample(self, ends_base: np.ndarray) -> None:
        cfg = self.config
        # While searching: as many as the spread needs, from max_particles up to the global count.
        low, high = (cfg.max_particles, self._global_count()) if self._searching else (cfg.min_particles,
                                                                                        cfg.max_particles)
        n = kld_sample_count(self._particles, self._weights, self._rng, low, high, cfg.pf_err, cfg.pf_z,
                             cfg.kld_bin_m, cfg.kld_bin_rad)
        # Nav2's share 1 - w_fast / w_slow, once the ratio is clearly down (noise keeps it near 1)
        random_share = 1.0 - self.likelihood_ratio if self.likelihood_ratio < cfg.recovery_trigger_ratio else 0.0
        if self._searching:
            random_share = max(random_share, cfg.recovery_lost_fraction)
        n_random = int(self._rng.binomial(n, random_share)) if random_share > 0 else 0
        kept = self._particles[low_variance_indices(self._weights, n - n_random, self._rng)]
        if n_random:
            kept = np.concatenate([kept, self._recovery_poses(n_random, ends_base)])
        self._particles = kept
        self._weights = np.full(n, 1.0 / n)

    def _recovery_poses(self, n: int, ends_base: np.ndarray) -> np.ndarray:
        """n poses drawn from the free space by how well they explain the scan: the best of
        recovery_candidates uniform poses, resampled by their scan likelihood."""
        cfg = self.config
        candidates = self._random_poses(max(cfg.recovery_candidates, n))
        if cfg.recovery_candidates == 0 or len(ends_base) == 0:
            return candidates[:n]
        step = max(1, len(ends_base) // 30)   # a coarse look at the scan is enough to rank them
        sum_log, _ = self._field.beam_sums(candidates, ends_base[::step], cubes=False)
        log_w = cfg.beam_exponent * step * sum_log
        w = np.exp(log_w - log_w.max())
        return candidates[low_variance_indices(w / w.sum(), n, self._rng)]

    def warm_up(self, scan: BeamScan) -> None:
        """Run every compiled pass of an update once (motion, sensor update, clustering, refinement,
        KLD resampling with recovery poses) on a copy of this filter, which is left as it was but for
        its likelihood tables, built for the range cap of scans like `scan`: the first call of each
        pass loads or compiles it (up to a second) and a new range cap rebuilds the tables (~25 ms),
        which would otherwise fall on the first real scans."""
        import copy

        pf = copy.deepcopy(self)
        pf.update(np.zeros(3), scan, 0)
        pf.update(np.array([0.3, 0.0, 0.1]), scan, 1)
        pf._refine(scan)
        pf.likelihood_ratio = 0.0  # a collapsed likelihood: resampling injects recovery poses
        pf._resample(pf._beams(scan)[2])
        range_max = self._beams(scan)[3]
        if abs(range_max - self._field.range_max_m) > 1e-9:
            self._field.set_range_max(range_max)

    def cluster(self) -> ClusterStats:
        """The heaviest cluster of the current weighted set."""
        return best_cluster(self.particles, self._weights, self.config.kld_bin_m, self.config.kld_bin_rad)

    def mean_and_covariance(self) -> tuple[np.ndarray, np.ndarray]:
        """(3,), (3, 3) of the whole weighted set."""
        return weighted_pose_stats(self.particles, self._weights)
