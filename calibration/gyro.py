"""Gyro integration over pose intervals, exact enough for sub-milliradian hand-eye residuals.

Each interval [t_k, t_{k+1}] (LiDAR clock) is cut into M equal sub-steps; the gyro, linearly
interpolated at each sub-step's midpoint on the IMU clock (t - offset), is composed step by step:
one batched exponential per sub-step over all intervals, never a loop over samples.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from calibration.streams import ImuStream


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
    # composed as quaternions (a product of 16 multiplies per interval and sub-step), converted once
    q = np.zeros((K, 4))
    q[:, 0] = 1.0
    mids = np.empty((K, M, 4)) if partials else None
    for j in range(M):
        step = w[:, j] * h[:, None]
        if partials:
            mids[:, j] = _quat_mul(q, _quat_exp(0.5 * step))
        q = _quat_mul(q, _quat_exp(step))
    R = _quat_to_matrix(q)
    if not partials:
        return GyroIntervals(R)
    mids = _quat_to_matrix(mids)
    return GyroIntervals(R, tau, np.repeat(h[:, None], M, axis=1), mids)


def _quat_exp(v: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors -> (..., 4) unit quaternions (w, x, y, z); series near zero."""
    theta = np.linalg.norm(v, axis=-1)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    k = np.where(small, 0.5 - theta**2 / 48, np.sin(0.5 * theta) / safe)
    return np.concatenate([np.cos(0.5 * theta)[..., None], k[..., None] * v], axis=-1)


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions (w, x, y, z): the rotation a then b (R_a R_b)."""
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def _quat_to_matrix(q: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (w, x, y, z) -> (..., 3, 3) rotation matrices (scipy normalises them)."""
    flat = q.reshape(-1, 4)[:, [1, 2, 3, 0]]
    return Rotation.from_quat(flat).as_matrix().reshape(q.shape[:-1] + (3, 3))
