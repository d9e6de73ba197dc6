"""Where the navigator thinks it is. For now ground truth plus Gaussian noise; a particle filter plugs
in later through the same `estimate` method."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from navigation.config import LocalisationConfig


class Localiser(Protocol):
    def estimate(self, true_pose: np.ndarray, t_s: float) -> np.ndarray:
        """-> (3,) (x, y, yaw) in the map frame."""


class NoisyGroundTruth:
    def __init__(self, config: LocalisationConfig | None = None):
        self.config = config or LocalisationConfig()
        self.rng = np.random.default_rng(self.config.seed)

    def estimate(self, true_pose: np.ndarray, t_s: float) -> np.ndarray:
        cfg = self.config
        noise = self.rng.normal(0.0, 1.0, 3) * np.array([cfg.noise_xy_m, cfg.noise_xy_m, np.radians(cfg.noise_yaw_deg)])
        return np.asarray(true_pose, dtype=float)[:3] + noise
