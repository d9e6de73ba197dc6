"""The particle filter's resampling and recovery (augmented MCL): a KLD-adaptive count drawn by the
weights, part of it scan-ranked random free-space poses while the short-term likelihood falls
below the long-term one, or while searching (global start, lost)."""

from __future__ import annotations

import numpy as np

from slam.amcl_start import FreeSpace, global_particle_count
from slam.config import AmclConfig
from slam.resampling import kld_sample_count, low_variance_indices
from slam.sensor_model import LikelihoodField


class LikelihoodTrend:
    """Short- and long-term averages of the scan likelihood of what the filter believes; their
    ratio falls when the scans stop fitting (a kidnapping, a wrong convergence)."""

    def __init__(self, config: AmclConfig):
        self.config = config
        self.w_slow = self.w_fast = 0.0
        self.ratio = 1.0   # short-term / long-term per-beam likelihood

    def add(self, w_avg: float) -> None:
        cfg = self.config
        self.w_slow = w_avg if self.w_slow == 0.0 else self.w_slow + cfg.recovery_alpha_slow * (w_avg - self.w_slow)
        self.w_fast = w_avg if self.w_fast == 0.0 else self.w_fast + cfg.recovery_alpha_fast * (w_avg - self.w_fast)
        self.ratio = self.w_fast / self.w_slow if self.w_slow > 0 else 1.0


def resampling_due(weights: np.ndarray, searching: bool, likelihood_ratio: float, config: AmclConfig) -> bool:
    """Selective resampling: only once the weights (M,) have degenerated (effective sample size
    below resample_neff_ratio of the set), or while random poses are to be injected. Each
    resampling adds its own noise; a scan that barely tells the particles apart needs none."""
    if searching or likelihood_ratio < config.recovery_trigger_ratio:
        return True
    n_eff = 1.0 / float(weights @ weights)
    return n_eff < config.resample_neff_ratio * len(weights)


class Resampler:
    """Draws the next particle set; random poses come from `free_space`, ranked on `field`."""

    def __init__(self, config: AmclConfig, free_space: FreeSpace, field: LikelihoodField):
        self.config = config
        self.free_space = free_space
        self.field = field

    def resample(self, particles: np.ndarray, weights: np.ndarray, searching: bool, likelihood_ratio: float,
                 hits_base: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """The new particles (n, 3), to be weighted uniformly; hits_base (K, 2): the last scan's end
        points in base_link, to rank the random poses."""
        cfg = self.config
        # While searching: as many as the spread needs, from max_particles up to the global count.
        low, high = (cfg.max_particles, global_particle_count(cfg)) if searching else (cfg.min_particles,
                                                                                      cfg.max_particles)
        n = kld_sample_count(particles, weights, rng, low, high, cfg.pf_err, cfg.pf_z, cfg.kld_bin_m, cfg.kld_bin_rad)
        # Nav2's share 1 - w_fast / w_slow, once the ratio is clearly down (noise keeps it near 1)
        random_share = 1.0 - likelihood_ratio if likelihood_ratio < cfg.recovery_trigger_ratio else 0.0
        if searching:
            random_share = max(random_share, cfg.recovery_lost_fraction)
        n_random = int(rng.binomial(n, random_share)) if random_share > 0 else 0
        kept = particles[low_variance_indices(weights, n - n_random, rng)]
        if n_random:
            kept = np.concatenate([kept, self.recovery_poses(n_random, hits_base, rng)])
        return kept

    def recovery_poses(self, n: int, hits_base: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """n poses drawn from the free space by how well they explain the scan: the best of
        recovery_candidates uniform poses, resampled by their scan likelihood."""
        cfg = self.config
        candidates = self.free_space.random_poses(max(cfg.recovery_candidates, n), rng)
        if cfg.recovery_candidates == 0 or len(hits_base) == 0:
            return candidates[:n]
        step = max(1, len(hits_base) // 30)   # a coarse look at the scan is enough to rank them
        sum_log, _ = self.field.beam_sums(candidates, hits_base[::step], cubes=False)
        log_w = cfg.beam_exponent * step * sum_log
        w = np.exp(log_w - log_w.max())
        return candidates[low_variance_indices(w / w.sum(), n, rng)]
