"""The live simulator's IMU: samples from the plant's poses on the terrain, one per control tick.

The offline simulator samples its continuous motion (`datasets.sim.imu`); the live plant is
stepped, so the IMU's motion comes from its poses: the specific force R_map_imu^T (a - g) and the
rate from the central differences of the poses a tick before and after, with the configured white
noise and turn-on biases (`ImuConfig`; no bias random walk). A sample is published one tick late,
once the pose after it is known.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from datasets.records import ImuSample
from datasets.sim.config import ImuConfig
from datasets.transforms import rotvec_of


class LiveImu:
    """Feed `add(stamp_ns, T_map_base)` every tick; it returns the sample of the tick before, or None."""

    def __init__(self, cfg: ImuConfig, T_base_imu: np.ndarray, rate_hz: float, seed: int = 0):
        self.cfg, self.T_base_imu = cfg, np.asarray(T_base_imu, np.float64)
        self._rng = np.random.default_rng([seed, 11])
        on = float(cfg.noise)
        self._gyro_bias = self._rng.normal(0, cfg.gyro_bias_initial_radps, 3) * on
        self._accel_bias = self._rng.normal(0, cfg.accel_bias_initial_mps2, 3) * on
        self._gyro_sigma = cfg.gyro_noise_density * np.sqrt(rate_hz) * on
        self._accel_sigma = cfg.accel_noise_density * np.sqrt(rate_hz) * on
        self._ticks: deque = deque(maxlen=3)   # (stamp_ns, T_map_imu)

    def add(self, stamp_ns: int, T_map_base: np.ndarray) -> ImuSample | None:
        self._ticks.append((int(stamp_ns), T_map_base @ self.T_base_imu))
        if len(self._ticks) < 3:
            return None
        (t0, T0), (t1, T1), (t2, T2) = self._ticks
        dt_a, dt_b = (t1 - t0) * 1e-9, (t2 - t1) * 1e-9
        velocity_a, velocity_b = (T1[:3, 3] - T0[:3, 3]) / dt_a, (T2[:3, 3] - T1[:3, 3]) / dt_b
        accel_map = (velocity_b - velocity_a) / (0.5 * (dt_a + dt_b))
        gravity = np.array([0.0, 0.0, -self.cfg.gravity_mps2])
        force = T1[:3, :3].T @ (accel_map - gravity)
        gyro = rotvec_of(T0[:3, :3].T @ T2[:3, :3]) / (dt_a + dt_b)
        return ImuSample(t1 + int(round(self.cfg.time_offset_s * 1e9)),
                         gyro + self._gyro_bias + self._rng.normal(0, 1, 3) * self._gyro_sigma,
                         force + self._accel_bias + self._rng.normal(0, 1, 3) * self._accel_sigma)
