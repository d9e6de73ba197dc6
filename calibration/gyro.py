"""Gyro integration over pose intervals, exact enough for sub-milliradian hand-eye residuals.

Each interval [t_k, t_{k+1}] (LiDAR clock) is cut into M equal sub-steps; the gyro, linearly
interpolated at each sub-step's midpoint on the IMU clock (t - offset), is composed step by step:
one batched exponential per sub-step over all intervals, never a loop over samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.streams import ImuStream
from datasets.transforms import exp_so3


@dataclass(frozen=True)
class GyroIntervals:
    """delta_R (K, 3, 3): IMU rotation over each interval. With partials: tau_s (K, M) sub-step
    midpoints (LiDAR clock), weights_s (K, M) sub-step lengths, R_mid (K, M, 3, 3) the rotation
    from the interval start to each midpoint."""

    delta_R: np.ndarray
    tau_s: np.ndarray | None = None
    weights_s: np.ndarray | None = None
    R_mid: np.ndarray | None = None


def substeps_for(imu: ImuStream, t0_s: np.ndarray, t1_s: np.ndarray, per_sample: float) -> int:
    longest = float(np.max(t1_s - t0_s)) if len(t0_s) else 0.0
    return max(4, int(np.ceil(per_sample * imu.rate_hz * longest)))


def integrate(imu: ImuStream, t0_s: np.ndarray, t1_s: np.ndarray, bias_radps: np.ndarray, offset_s: float,
              substeps: int, partials: bool = False) -> GyroIntervals:
    """Rotation of the IMU over LiDAR-clock intervals [t0, t1] (K,), gyro bias removed."""
    M = substeps
    h = (t1_s - t0_s) / M                                   # (K,)
    tau = t0_s[:, None] + (np.arange(M)[None, :] + 0.5) * h[:, None]
    w = imu.gyro_at(tau - offset_s) - bias_radps            # (K, M, 3)
    K = len(t0_s)
    R = np.broadcast_to(np.eye(3), (K, 3, 3)).copy()
    mids = np.empty((K, M, 3, 3)) if partials else None
    for j in range(M):
        step = w[:, j] * h[:, None]
        if partials:
            mids[:, j] = R @ exp_so3(0.5 * step)
        R = R @ exp_so3(step)
    if not partials:
        return GyroIntervals(R)
    return GyroIntervals(R, tau, np.repeat(h[:, None], M, axis=1), mids)
