"""The particle filter's sensor update: each particle weighted by how well the scan fits the map
from its pose (slam.sensor_model), and a per-particle scan quality that any beam count compares."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from datasets.records import OccupancyGrid
from slam.beam_scan import BeamScan, Beams
from slam.config import AmclConfig
from slam.resampling import tempering_exponent
from slam.sensor_model import BeamModel, LikelihoodField


class Weighted(NamedTuple):
    weights: np.ndarray   # (M,) normalised posterior weights
    quality: np.ndarray   # (M,) geometric mean of the per-beam likelihood (0 without hits)


class SensorUpdate:
    """The laser model of the config (likelihood field, or the beam model) on `grid`."""

    def __init__(self, grid: OccupancyGrid, config: AmclConfig):
        self.config = config
        self.grid = grid
        cfg = config
        range_max = cfg.laser_max_range if cfg.laser_max_range > 0 else 100.0
        self.field = LikelihoodField(grid, cfg.z_hit, cfg.z_rand, cfg.sigma_hit,
                                     cfg.laser_likelihood_max_dist, range_max)
        self._beam_model = None   # built on first use

    def set_range_max(self, range_max_m: float) -> None:
        """The likelihood tables for scans capped at range_max_m (rebuilt only when it changes)."""
        if abs(range_max_m - self.field.range_max_m) > 1e-9:
            self.field.set_range_max(range_max_m)

    def weigh(self, particles: np.ndarray, prior: np.ndarray, scan: BeamScan, beams: Beams,
              tempered: bool) -> Weighted:
        """Posterior weights of particles (M, 3) with prior weights (M,) given the scan's beams.

        tempered : keep the other places that explain the scan alive (while searching): the
        likelihood is raised to the power that keeps search_min_ess_ratio of the set effective."""
        cfg = self.config
        self.set_range_max(beams.range_max_m)
        # Log-weights over particles x beams, plus a per-beam quality for recovery.
        hits = beams.hits
        n_hits = len(hits)
        if n_hits:
            sum_log, sum_cubes = self.field.beam_sums(particles, hits, cubes=cfg.laser_score == "sum_cubes")
            quality = np.exp(sum_log / n_hits)   # geometric mean per beam: any beam count compares
        else:
            sum_log = sum_cubes = quality = np.zeros(len(particles))
        if cfg.laser_model_type == "beam":
            if self._beam_model is None:
                self._beam_model = BeamModel(self.grid, cfg.z_hit, cfg.z_short, cfg.z_max, cfg.z_rand,
                                             cfg.sigma_hit, cfg.lambda_short)
            sum_log, sum_cubes = self._beam_model.beam_sums(particles, beams.ranges_m, beams.angles_rad,
                                                            scan.sensor_pose, beams.range_max_m)
        log_l = np.log1p(sum_cubes) if cfg.laser_score == "sum_cubes" else cfg.beam_exponent * sum_log
        log_prior = np.log(np.maximum(prior, 1e-300))
        if tempered:
            log_l = log_l * tempering_exponent(log_l, log_prior, cfg.search_min_ess_ratio)
        log_w = log_l + log_prior
        weights = np.exp(log_w - log_w.max())
        weights /= weights.sum()
        return Weighted(weights, quality)
