"""The two signals a calibration compares, as arrays on one time axis (float seconds from `epoch_ns`).

`ImuStream`: IMU samples on the IMU's clock. `PoseStream`: poses of the other sensor (LiDAR
odometry or a given trajectory) on its clock, T_world_sensor split into rotations and positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

GAP_SAMPLES = 10     # a stretch without samples this many sample periods long is a gap ...
MIN_GAP_S = 0.05     # ... and at least this long (a few dropped samples are no gap)


@dataclass(frozen=True)
class ImuStream:
    """t_s (N,) seconds from the epoch, gyro_radps (N, 3), accel_mps2 (N, 3), IMU frame."""

    t_s: np.ndarray
    gyro_radps: np.ndarray
    accel_mps2: np.ndarray
    frame: str = "imu_link"

    def gyro_at(self, t_s: np.ndarray) -> np.ndarray:
        """Gyro linearly interpolated at IMU-clock times t_s (...,) -> (..., 3)."""
        return _interp3(t_s, self.t_s, self.gyro_radps)

    def accel_at(self, t_s: np.ndarray) -> np.ndarray:
        return _interp3(t_s, self.t_s, self.accel_mps2)

    @property
    def rate_hz(self) -> float:
        return float(1.0 / np.median(np.diff(self.t_s))) if self.t_s.size > 1 else 0.0

    def gaps(self) -> tuple[np.ndarray, np.ndarray]:
        """(starts (G,), ends (G,)) s of the stretches without a sample longer than GAP_SAMPLES
        periods (at least MIN_GAP_S): there the interpolated gyro and accelerometer are made up."""
        if self.t_s.size < 2:
            return np.zeros(0), np.zeros(0)
        step = np.diff(self.t_s)
        wide = np.flatnonzero(step > max(GAP_SAMPLES * float(np.median(step)), MIN_GAP_S))
        return self.t_s[wide], self.t_s[wide + 1]

    def covers(self, t0_s: np.ndarray, t1_s: np.ndarray) -> np.ndarray:
        """Whether samples span each IMU-clock interval [t0, t1] (...,) throughout: inside the
        stream and across none of its gaps -> (...,) bool."""
        t0_s, t1_s = np.asarray(t0_s, dtype=np.float64), np.asarray(t1_s, dtype=np.float64)
        g0, g1 = self.gaps()
        across = np.searchsorted(g0, t1_s, side="left") > np.searchsorted(g1, t0_s, side="right")
        return (t0_s >= self.t_s[0]) & (t1_s <= self.t_s[-1]) & ~across


@dataclass(frozen=True)
class PoseStream:
    """t_s (K,) seconds from the epoch, R_world_sensor (K, 3, 3), p_world_sensor (K, 3)."""

    t_s: np.ndarray
    R_world_sensor: np.ndarray
    p_world_sensor: np.ndarray
    frame: str = "lidar_link"

    def rate_increments(self) -> tuple[np.ndarray, np.ndarray]:
        """Rotation increments R_k^T R_{k+1} as rotation vectors (K-1, 3) in the sensor frame, and
        the interval lengths (K-1,) s."""
        dR = np.einsum("kji,kjl->kil", self.R_world_sensor[:-1], self.R_world_sensor[1:])
        return Rotation.from_matrix(dR).as_rotvec(), np.diff(self.t_s)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if self.t_s.size else 0.0


def _interp3(t: np.ndarray, ts: np.ndarray, values: np.ndarray) -> np.ndarray:
    t = np.asarray(t, dtype=np.float64)
    flat = t.reshape(-1)
    out = np.column_stack([np.interp(flat, ts, values[:, i]) for i in range(3)])
    return out.reshape(t.shape + (3,))


def log_so3(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations -> (..., 3) rotation vectors.

    From the trace and the skew part directly (the fits evaluate it hundreds of times on thousands
    of small rotations); within 1e-3 rad of a half turn, where the skew part vanishes, by scipy."""
    shape = R.shape[:-2]
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    skew = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1)
    cos = np.clip(0.5 * (R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0), -1.0, 1.0)
    sin = 0.5 * np.linalg.norm(skew, axis=-1)
    theta = np.arctan2(sin, cos)
    small = theta < 1e-4
    scale = np.where(small, 0.5 + theta**2 / 12, theta / (2 * np.where(small, 1.0, sin)))
    out = scale[:, None] * skew
    near_pi = theta > np.pi - 1e-3
    if near_pi.any():
        out[near_pi] = Rotation.from_matrix(R[near_pi]).as_rotvec()
    return out.reshape(shape + (3,))
