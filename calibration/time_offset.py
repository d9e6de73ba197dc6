"""Coarse IMU time offset: the shift that best correlates the angular-rate magnitudes.

Magnitudes do not depend on the unknown rotation between the sensors, so this needs no other
estimate. For each candidate offset d the gyro is averaged over each pose interval [t_k - d,
t_{k+1} - d] of the IMU clock (from its running integral, so a candidate costs one interpolation)
and compared with the pose stream's rate over [t_k, t_{k+1}]; the peak of the normalised
correlation is refined by a parabola through its neighbours. The result is refined jointly with
the rotation in `rotation.py`.
"""

from __future__ import annotations

import numpy as np

from calibration.streams import ImuStream, PoseStream


def rate_magnitudes(poses: PoseStream) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Interval starts, ends (K-1,) s and the pose stream's angular-rate magnitudes (K-1,) rad/s."""
    rotvec, dt = poses.rate_increments()
    return poses.t_s[:-1], poses.t_s[1:], np.linalg.norm(rotvec, axis=1) / dt


def mean_gyro(imu: ImuStream, t0_s: np.ndarray, t1_s: np.ndarray) -> np.ndarray:
    """Mean gyro vector (..., 3) over IMU-clock intervals [t0, t1] (...,), trapezoid integral."""
    steps = np.diff(imu.t_s)[:, None] * 0.5 * (imu.gyro_radps[1:] + imu.gyro_radps[:-1])
    running = np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    lo = np.stack([np.interp(t0_s, imu.t_s, running[:, i]) for i in range(3)], axis=-1)
    hi = np.stack([np.interp(t1_s, imu.t_s, running[:, i]) for i in range(3)], axis=-1)
    return (hi - lo) / (t1_s - t0_s)[..., None]


def coarse_time_offset(poses: PoseStream, imu: ImuStream, max_offset_s: float,
                       step_s: float = 0.001) -> tuple[float, float, np.ndarray, np.ndarray]:
    """Offset d (s, added to IMU stamps), its peak correlation, and the curve (candidates (D,), corr (D,))."""
    t0, t1, rate = rate_magnitudes(poses)
    candidates = np.arange(-max_offset_s, max_offset_s + step_s / 2, step_s)
    # only intervals the IMU covers for every candidate
    inside = imu.covers(t0 - max_offset_s, t1 + max_offset_s)
    t0, t1, rate = t0[inside], t1[inside], rate[inside]
    gyro = np.linalg.norm(mean_gyro(imu, t0[None, :] - candidates[:, None], t1[None, :] - candidates[:, None]), axis=-1)
    a = rate - rate.mean()
    b = gyro - gyro.mean(axis=1, keepdims=True)
    corr = (b @ a) / (np.linalg.norm(b, axis=1) * np.linalg.norm(a) + 1e-12)
    i = int(np.argmax(corr))
    best = candidates[i]
    if 0 < i < len(corr) - 1:
        denom = corr[i - 1] - 2 * corr[i] + corr[i + 1]
        if denom < 0:
            best += 0.5 * step_s * (corr[i - 1] - corr[i + 1]) / denom
    return float(best), float(corr[i]), candidates, corr


# Pose intervals turning at least this fast compare the gyro's scale: there a gyro's noise over
# 0.1 s (about 0.03 rad/s) and its bias are a few percent of the rate.
TURNING_RADPS = 0.2


def gyro_scale(poses: PoseStream, imu: ImuStream, offset_s: float, min_intervals: int = 10) -> tuple[float, float, float] | None:
    """(ratio, gyro, poses): the mean gyro rate magnitude (rad/s) over the pose intervals that turn
    at TURNING_RADPS or more and that the IMU covers at `offset_s`, the poses' own over them, and
    their ratio: about 1 unless the gyro is in other units (57.3 for deg/s). None with fewer than
    `min_intervals` such intervals."""
    t0, t1, rate = rate_magnitudes(poses)
    use = (rate >= TURNING_RADPS) & imu.covers(t0 - offset_s, t1 - offset_s)
    if use.sum() < min_intervals:
        return None
    gyro = float(np.linalg.norm(mean_gyro(imu, t0[use] - offset_s, t1[use] - offset_s), axis=-1).mean())
    moved = float(rate[use].mean())
    return gyro / moved, gyro, moved
