"""AMCL: Monte Carlo localisation on an occupancy grid (Nav2's nav2_amcl, vectorised).

Each `update` (1) predicts every particle with the odometry since the last prediction once the
robot has moved update_min_d / update_min_a (the gate decides when the sensor update is due; the
motion below it is kept, not lost), (2) weights them with the laser when a scan is due, (3) takes
the pose from the heaviest cluster and judges it (explained beams, short/long-term likelihood,
cluster weight) and, once converged, refines it against the map with the whole scan; while
tracking, it restarts the particles where another place explains the scans clearly better (a start
one orchard alley over, slam.amcl_alternatives), (4) resamples (selectively when so configured)
with a KLD-adaptive count, injecting scan-ranked random free-space poses when the short-term
likelihood falls below the long-term one, or while searching (global start, lost) until converged
(augmented MCL). Between sensor updates the pose is the last estimate composed with odometry.

While searching, look-alike places are kept in play: a global start spreads global_particles
(KLD-adaptive down to max_particles), each scan's likelihood is tempered so that it cannot
collapse the cloud onto the first place that explains it, and the best cluster is trusted only
once it has held over search_confirm_m of driving.

The steps live in their own modules, in the order above: slam.amcl_motion (1),
slam.amcl_sensor_update (2), slam.amcl_estimate and slam.amcl_alternatives (3),
slam.amcl_resampling (4); slam.amcl_start places the first particles and the random ones,
slam.beam_scan holds the scan and its beams.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np

from datasets.records import OccupancyGrid
from slam import errors
from slam.amcl_alternatives import CHECK_BEAMS, AlternativeCheck, Relocalisation
from slam.amcl_estimate import EstimateTracker
from slam.amcl_motion import MotionUpdate
from slam.amcl_resampling import LikelihoodTrend, Resampler, resampling_due
from slam.amcl_sensor_update import SensorUpdate
from slam.amcl_start import FreeSpace, global_particle_count, initial_covariance, poses_around
from slam.beam_scan import BeamScan, Beams, beam_scan_from_laser, select_beams
from slam.config import AmclConfig
from slam.motion_model import compose, inverse
from slam.pose_clusters import ClusterStats, best_cluster

__all__ = ["BeamScan", "ParticleFilter", "PoseEstimate", "Relocalisation", "beam_scan_from_laser"]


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
    relocalised: bool = False # this update restarted the filter at a place that explains the scans better


class ParticleFilter:
    """Localise base_link in the map of `grid` from odometry and planar scans."""

    def __init__(self, grid: OccupancyGrid, config: AmclConfig | None = None):
        self.config = config or AmclConfig()
        self.grid = grid
        self._rng = np.random.default_rng(self.config.seed)   # one stream for every draw, in order
        self._free_space = FreeSpace(grid)
        self._sensor = SensorUpdate(grid, self.config)
        self._resampler = Resampler(self.config, self._free_space, self._sensor.field)
        self._alternatives = AlternativeCheck(self.config, self._free_space, self._sensor.field)
        self.relocalisations: list[Relocalisation] = []   # every restart at a better place, in order
        self._particles: np.ndarray | None = None
        self._weights: np.ndarray | None = None
        self._resample_hits: np.ndarray | None = None   # a resampling left for `finish_update`
        self._reset_tracking()

    # -- state ------------------------------------------------------------------------------
    def _reset_tracking(self) -> None:
        self._motion = MotionUpdate(self.config)
        self._trend = LikelihoodTrend(self.config)
        self._estimate = EstimateTracker(self.config, self._sensor.field)
        self._alternatives.reset()
        self._updates = 0

    @property
    def particles(self) -> np.ndarray:
        """(M, 3) x, y, yaw in the map frame, at the last odometry pose given (the motion since
        the last prediction applied without noise)."""
        self.finish_update()
        return self._motion.carried(self._require_particles())

    @property
    def weights(self) -> np.ndarray:
        """(M,) normalised weights."""
        self.finish_update()
        self._require_particles()
        return self._weights

    @property
    def particle_count(self) -> int:
        """How many particles the filter holds, its resampling finished."""
        self.finish_update()
        return len(self._require_particles())

    # What the last sensor update found, for reports.
    @property
    def explained_fraction(self) -> float:
        """Share of the last scan's beams that the map explains at the estimate."""
        return self._estimate.explained_fraction

    @property
    def cluster_weight(self) -> float:
        """Share of the weight in the best cluster."""
        return self._estimate.cluster_weight

    @property
    def likelihood_ratio(self) -> float:
        """Short-term / long-term per-beam likelihood."""
        return self._trend.ratio

    @property
    def refined_shift_m(self) -> float:
        """How far the last refinement moved the cluster mean."""
        return self._estimate.refined_shift_m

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
        self._estimate.start(particles, self._weights)

    # -- the start --------------------------------------------------------------------------
    def set_initial_pose(self, pose: np.ndarray, covariance: np.ndarray | None = None) -> None:
        """Particles (max_particles) drawn around pose (3,) with covariance (3, 3) over x, y, yaw
        (default: initial_cov_xx/yy/aa)."""
        pose = self._free_space.check_pose(pose)
        covariance = initial_covariance(self.config, covariance)
        self._set_particles(poses_around(pose, covariance, self.config.max_particles, self._rng))

    def set_global(self) -> None:
        """global_particles (at least max_particles) spread uniformly over the map's free cells,
        with uniform yaw."""
        self._set_particles(self._free_space.random_poses(global_particle_count(self.config), self._rng))
        self._estimate.searching = self._estimate.lost = True   # no pose to trust until the scans agree on one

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
        if self._motion.anchor is None:
            self._estimate.odom = odom
        # 1. Predict with the whole step since the last prediction.
        self._particles = self._motion.predict(self._particles, odom, scan is not None, self._rng)
        # 2-4. The sensor update, the estimate and resampling, when a scan is due.
        relocalised_before = len(self.relocalisations)
        updated = self._sensor_update(scan, odom, stamp_ns) if scan is not None and self._motion.sensor_pending \
            else False
        if not defer_resampling:
            self.finish_update()
        est = self._estimate
        pose = est.at(odom)
        return PoseEstimate(int(stamp_ns), pose, est.covariance.copy(), compose(pose, inverse(odom)),
                            len(self._particles), updated, est.converged, est.lost,
                            len(self.relocalisations) > relocalised_before)

    def _sensor_update(self, scan: BeamScan, odom: np.ndarray, stamp_ns: int) -> bool:
        cfg = self.config
        beams = self._beams(scan)
        if len(beams.ranges_m) == 0:
            return False
        # 2. Weight by the scan; the likelihood of what the filter believes (injected particles
        #    the scan rejects do not count) feeds the short/long-term averages.
        weighted = self._sensor.weigh(self._particles, self._weights, scan, beams, tempered=self._estimate.searching)
        self._trend.add(float(weighted.weights @ weighted.quality))
        # 3. Pose of the heaviest cluster, whether to trust it, and once trusted its refinement.
        hits = beams.hits
        self._estimate.update(self._particles, weighted.weights, hits, odom, self._trend.ratio)
        if self._estimate.converged and cfg.refine_estimate:
            self._estimate.refine(scan)
        #    While tracking, whether another place explains the scans clearly better.
        if cfg.alternatives_check and not self._estimate.searching and self._alternatives.due():
            found = self._alternatives.step(self._estimate.pose, odom, self._beams(scan, CHECK_BEAMS).hits, stamp_ns)
            if found is not None:
                self._restart_at(found, odom)
                return True
        # 4. Resample (KLD count), part of it random poses while the likelihood collapses.
        self._updates += 1
        self._weights = weighted.weights
        if self._updates % cfg.resample_interval == 0 \
                and resampling_due(self._weights, self._estimate.searching, self._trend.ratio, cfg):
            self._resample_hits = hits
        self._motion.sensor_pending = False
        return True

    def _restart_at(self, found: Relocalisation, odom: np.ndarray) -> None:
        """Particles drawn around the better place (the initial covariance), at odometry pose
        `odom` (3,), where the motion update left the old ones; the judgement starts anew."""
        cfg = self.config
        covariance = initial_covariance(cfg, None)
        self._particles = poses_around(found.to_pose, covariance, cfg.max_particles, self._rng)
        self._weights = np.full(len(self._particles), 1.0 / len(self._particles))
        self._trend = LikelihoodTrend(cfg)
        self._estimate = EstimateTracker(cfg, self._sensor.field)
        self._estimate.start(self._particles, self._weights)
        self._estimate.pose, self._estimate.odom = found.to_pose.copy(), odom
        self._alternatives.reset()
        self._motion.sensor_pending = False
        self.relocalisations.append(found)

    def finish_update(self) -> None:
        """Run the resampling that `update(..., defer_resampling=True)` left, if any."""
        hits, self._resample_hits = self._resample_hits, None
        if hits is not None:
            self._resample(hits)

    def _resample(self, hits_base: np.ndarray) -> None:
        self._particles = self._resampler.resample(self._particles, self._weights, self._estimate.searching,
                                                   self._trend.ratio, hits_base, self._rng)
        n = len(self._particles)
        self._weights = np.full(n, 1.0 / n)

    def _beams(self, scan: BeamScan, max_beams: int | None = None) -> Beams:
        return select_beams(scan, self.config, max_beams)

    def sensor_due(self, odom_pose: np.ndarray) -> bool:
        """Whether `update` at this odometry pose (3,) would use a scan: one is pending, or the robot
        has moved update_min_d / update_min_a since the last prediction. A caller may skip preparing
        (slicing, deskewing) a scan that would not be used; `update` with None then does the same."""
        return self._motion.sensor_due(np.asarray(odom_pose, dtype=np.float64).reshape(-1))

    def warm_up(self, scan: BeamScan) -> None:
        """Run every compiled pass of an update once (motion, sensor update, clustering, refinement,
        the wrong-place check, KLD resampling with recovery poses) on a copy of this filter, which is
        left as it was but for its likelihood tables, built for the range cap of scans like `scan`: the
        first call of each pass loads or compiles it (up to a second) and a new range cap rebuilds the
        tables (~25 ms), which would otherwise fall on the first real scans."""
        pf = copy.deepcopy(self)
        pf.update(np.zeros(3), scan, 0)
        pf.update(np.array([0.3, 0.0, 0.1]), scan, 1)
        pf._estimate.refine(scan)
        pf._alternatives.step(pf._estimate.pose, np.array([0.3, 0.0, 0.1]), pf._beams(scan, CHECK_BEAMS).hits, 1)
        pf._trend.ratio = 0.0  # a collapsed likelihood: resampling injects recovery poses
        pf._resample(pf._beams(scan).ends_base)
        self._sensor.set_range_max(self._beams(scan).range_max_m)

    def cluster(self) -> ClusterStats:
        """The heaviest cluster of the current weighted set."""
        return best_cluster(self.particles, self._weights, self.config.kld_bin_m, self.config.kld_bin_rad)
