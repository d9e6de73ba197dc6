"""6-axis IMU samples from the continuous motion: exact rates and specific force, plus noise.

Measurement model (per axis, discrete at rate f): gyro = omega + b_g + n_g, accel = R^T (a - g) +
b_a + n_a, with white noise sigma = density * sqrt(f) and biases doing a random walk with
sigma = random_walk / sqrt(f) per sample. A positive `time_offset_s` stamps each sample late:
stamp = true time + offset.
"""

from __future__ import annotations

import numpy as np

from datasets.sim.config import ImuConfig
from datasets.sim.motion import Motion


class ImuModel:
    """Stateful (the biases), so consecutive `samples` calls continue one noise sequence."""

    def __init__(self, cfg: ImuConfig, T_base_imu: np.ndarray, seed: int = 0):
        self.cfg = cfg
        self.T_base_imu = T_base_imu
        self._rng = np.random.default_rng([seed, 3])
        on = cfg.noise
        self.gyro_bias = self._rng.normal(0, cfg.gyro_bias_initial_radps, 3) * on
        self.accel_bias = self._rng.normal(0, cfg.accel_bias_initial_mps2, 3) * on

    def true_samples(self, motion: Motion, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free gyro (N, 3) rad/s and specific force (N, 3) m/s^2 in the IMU frame at true times t_s."""
        R, _, _, a, w, _ = motion.frame_kinematics(t_s, self.T_base_imu)
        gravity = np.array([0.0, 0.0, -self.cfg.gravity_mps2])
        accel = np.einsum("nji,nj->ni", R, a - gravity)
        return w, accel

    def samples(self, motion: Motion, t_s: np.ndarray) -> dict:
        """Measured samples at true times t_s (N,): stamps_ns (N,) int64, gyro, accel, and the biases."""
        c = self.cfg
        gyro, accel = self.true_samples(motion, t_s)
        n = t_s.shape[0]
        gyro_bias = np.tile(self.gyro_bias, (n, 1))
        accel_bias = np.tile(self.accel_bias, (n, 1))
        if c.noise:
            root_f = np.sqrt(c.rate_hz)
            gyro_bias = self.gyro_bias + np.cumsum(self._rng.normal(0, c.gyro_bias_random_walk / root_f, (n, 3)), axis=0)
            accel_bias = self.accel_bias + np.cumsum(self._rng.normal(0, c.accel_bias_random_walk / root_f, (n, 3)), axis=0)
            self.gyro_bias, self.accel_bias = gyro_bias[-1].copy(), accel_bias[-1].copy()
            gyro = gyro + gyro_bias + self._rng.normal(0, c.gyro_noise_density * root_f, (n, 3))
            accel = accel + accel_bias + self._rng.normal(0, c.accel_noise_density * root_f, (n, 3))
        stamps_ns = np.round((t_s + c.time_offset_s) * 1e9).astype(np.int64)
        return {"stamps_ns": stamps_ns, "gyro": gyro, "accel": accel, "gyro_bias": gyro_bias, "accel_bias": accel_bias}
