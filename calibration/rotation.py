"""Rotation, gyro bias and time offset by hand-eye on rotation increments.

Between two poses k, k+m of the other sensor (span_s apart) its rotation increment dR_L equals the
IMU's, seen through the extrinsic: dR_L = R_LI dR_I(b_g, d) R_LI^T, where dR_I integrates the gyro
minus its bias b_g over the interval shifted by the time offset d (`gyro.py`). The start is a Wahba
(SVD) solution on the increments' rotation vectors with the prior mixed in at a small weight,
so that directions the motion leaves free stay at the prior; then robust (soft-L1) least
squares on all seven unknowns. The rotation is perturbed on the right, R_LI Exp(phi), phi in
the IMU frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.gyro import integrate, substeps_for
from calibration.sandwich import bartlett_meat, sandwich_information, window_scores
from calibration.streams import ImuStream, PoseStream, log_so3
from datasets.transforms import exp_so3


@dataclass(frozen=True)
class RotationFit:
    """R_lidar_imu (3, 3), gyro_bias_radps (3,), time_offset_s; information (7, 7) in (phi, b_g, d)
    (sandwich.py: the increments' errors as they are, correlated and largest in the turns);
    sigma_rad: the per-increment noise the residuals show."""

    R_lidar_imu: np.ndarray
    gyro_bias_radps: np.ndarray
    time_offset_s: float
    information: np.ndarray
    sigma_rad: float
    residuals_rad: np.ndarray   # (K, 3) at the solution, unwhitened
    inliers: float              # share of increments within the robust scale
    half_offsets_s: np.ndarray  # (2,) the offset over each half of the increments (half_offsets)
    half_sigmas_s: np.ndarray   # (2,) their 1-sigma


def wahba(a: np.ndarray, b: np.ndarray, R_prior: np.ndarray, prior_weight: float) -> np.ndarray:
    """R minimising sum |a_k - R b_k|^2 + prior_weight |R - R_prior|^2; a, b (K, 3)."""
    B = a.T @ b + prior_weight * R_prior
    U, _, Vt = np.linalg.svd(B)
    S = np.diag([1.0, 1.0, np.linalg.det(U @ Vt)])
    return U @ S @ Vt


def _residuals(poses_dR: np.ndarray, imu_dR: np.ndarray, R: np.ndarray) -> np.ndarray:
    """log(dR_L^T R dR_I R^T) (K, 3)."""
    return log_so3(np.swapaxes(poses_dR, 1, 2) @ (R @ imu_dR @ R.T))


class HandEye:
    """The increments of one recording, ready for repeated evaluation."""

    def __init__(self, poses: PoseStream, imu: ImuStream, substeps_per_sample: float, max_offset_s: float,
                 span_s: float = 0.0):
        """Increments from each pose to the one span_s later (at least the next). The offset shows
        as the change of the rate across an increment, which grows with its length while the poses'
        own errors do not: LiDAR odometry trails every change of the turn rate by a few mrad and
        catches up once it is steady, as large as the offset's signal over 0.1 s but small over
        0.5 s."""
        t = poses.t_s
        steps = 1 if len(t) < 2 else int(np.clip(round(span_s / np.median(np.diff(t))), 1, len(t) - 1))
        t0, t1 = t[:-steps], t[steps:]
        inside = imu.covers(t0 - max_offset_s, t1 + max_offset_s)
        self.t0, self.t1, self.steps = t0[inside], t1[inside], steps
        R = poses.R_world_sensor
        self.poses_dR = np.einsum("kji,kjl->kil", R[:-steps], R[steps:])[inside]
        lo, hi, rate = neighbour_rates(poses)
        ends = (np.arange(len(t) - steps)[inside], np.arange(steps, len(t))[inside])
        self.rate_windows = [(t[lo[e]], t[hi[e]]) for e in ends]   # around each increment's start and end pose
        self.pose_rate_change = rate[ends[1]] - rate[ends[0]]       # (K, 3) the other sensor's, own frame
        self.imu = imu
        self.substeps = substeps_for(imu, self.t0, self.t1, substeps_per_sample)
        self._last = (None, None)

    def imu_increments(self, bias: np.ndarray, offset_s: float) -> np.ndarray:
        key = (*np.asarray(bias, float).tolist(), float(offset_s))
        if self._last[0] != key:  # rotation-only perturbations reuse the last integration
            self._last = (key, integrate(self.imu, self.t0, self.t1, bias, offset_s, self.substeps).delta_R)
        return self._last[1]

    def residuals(self, R: np.ndarray, bias: np.ndarray, offset_s: float) -> np.ndarray:
        return _residuals(self.poses_dR, self.imu_increments(bias, offset_s), R)

    def initial_rotation(self, R_prior: np.ndarray, offset_s: float) -> np.ndarray:
        a = log_so3(self.poses_dR)
        b = log_so3(self.imu_increments(np.zeros(3), offset_s))
        weight = 1e-3 * float(np.sum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1)))
        return wahba(a, b, R_prior, weight)

    def fit(self, R0: np.ndarray, offset0_s: float, robust_scale: float) -> RotationFit:
        """Robust Gauss-Newton on (phi, b_g, d) from R0, zero bias and the coarse offset."""
        bias = np.zeros(3)
        sigma = _robust_sigma(self.residuals(R0, bias, offset0_s))
        R, bias, offset, _ = self._refine(R0, bias, offset0_s, sigma, robust_scale, iterations=6)
        sigma = _robust_sigma(self.residuals(R, bias, offset))   # the noise the solution shows
        R, bias, offset, jac = self._refine(R, bias, offset, sigma, robust_scale, iterations=4)
        res = self.residuals(R, bias, offset)
        scores, bread = window_scores(jac, (res / sigma).ravel(), 3, robust_scale)
        # an increment shares poses with those up to `steps` away; Bartlett weights over twice that
        info = sandwich_information(bread, bartlett_meat(scores, 2 * self.steps), correlation_length(res, 10 * self.steps))
        share = np.sqrt(np.r_[np.ones(6), self.offset_signal_share(R, offset)])  # the offset column's own gyro noise is no information
        inliers = float(np.mean(np.linalg.norm(res, axis=1) < robust_scale * sigma * np.sqrt(3)))
        info = info * np.outer(share, share)
        halves, half_sigmas = half_offsets(jac, (res / sigma).ravel(), robust_scale, offset,
                                           float(np.sqrt(max(np.linalg.pinv(info)[6, 6], 0.0))))
        return RotationFit(R, bias, offset, info, sigma, res, inliers, halves, half_sigmas)

    def offset_column(self, R: np.ndarray, offset_s: float, smooth_s: float = 0.05) -> np.ndarray:
        """d(residual)/d(offset) (K, 3) from the gyro averaged over +-smooth_s: shifting the window
        trades the rate at its start for the rate at its end. The raw samples would put their own
        noise into this derivative and make the offset look better determined than it is."""
        from calibration.time_offset import mean_gyro

        def rate(t):
            return mean_gyro(self.imu, t - offset_s - smooth_s, t - offset_s + smooth_s)

        return -(rate(self.t1) - rate(self.t0)) @ R.T

    def offset_signal_share(self, R: np.ndarray, offset_s: float) -> float:
        """Share of the offset column's energy that is the rate change itself, not gyro noise.

        The column is built from the gyro, so its noise counts in its self-product as if it were
        signal (planar rows: 5x the signal; the claimed sigma was 2-3x too small). The product with
        the same rate change seen by the other sensor, whose noise is independent of the gyro's,
        keeps only the signal."""
        from calibration.time_offset import mean_gyro

        (a0, b0), (a1, b1) = self.rate_windows
        gyro_change = (mean_gyro(self.imu, a1 - offset_s, b1 - offset_s) - mean_gyro(self.imu, a0 - offset_s, b0 - offset_s)) @ R.T
        column = self.offset_column(R, offset_s)
        energy = float(np.sum(column**2))
        return float(np.clip(np.sum(gyro_change * self.pose_rate_change) / energy, 0.0, 1.0)) if energy > 0 else 0.0

    def _refine(self, R, bias, offset, sigma, robust_scale, iterations: int = 4):
        """Iteratively reweighted Gauss-Newton with the smoothed offset column (see offset_column);
        returns the solution and its whitened jacobian (3K, 7)."""
        dt = (self.t1 - self.t0)[:, None, None]
        for _ in range(iterations):
            imu_dR = self.imu_increments(bias, offset)
            r = (_residuals(self.poses_dR, imu_dR, R) / sigma).ravel()
            # first order in the (small) increments: r ~ R theta_I - theta_L
            J_phi = R @ (np.eye(3) - imu_dR)                 # (K, 3, 3)
            J_bias = -np.broadcast_to(R, imu_dR.shape) * dt
            J = np.concatenate([J_phi, J_bias, self.offset_column(R, offset)[:, :, None]], axis=2).reshape(-1, 7) / sigma
            z = np.abs(r) / robust_scale
            w = 1.0 / np.sqrt(1.0 + z**2)                     # soft-L1 weights
            Jw = J * w[:, None]
            step = -np.linalg.solve(Jw.T @ J + 1e-9 * np.eye(7), Jw.T @ r)
            R, bias, offset = R @ exp_so3(step[:3]), bias + step[3:6], offset + step[6]
            if np.abs(step[6]) < 1e-6 and np.linalg.norm(step[:6]) < 1e-7:
                break
        return R, bias, offset, J


def neighbour_rates(poses: PoseStream) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The body-frame rate (K, 3) at each pose from its two neighbours (one-sided at the ends), and
    the indices (K,), (K,) of the poses it spans."""
    k = np.arange(len(poses.t_s))
    lo, hi = np.clip(k - 1, 0, None), np.clip(k + 1, None, len(k) - 1)
    R = poses.R_world_sensor
    dR = np.einsum("kji,kjl->kil", R[lo], R[hi])
    return lo, hi, log_so3(dR) / (poses.t_s[hi] - poses.t_s[lo])[:, None]


def offset_sigma_s(fit: RotationFit) -> float:
    """1-sigma of the time offset from a fit's information."""
    cov = np.linalg.pinv(fit.information)
    return float(np.sqrt(max(cov[6, 6], 0.0)))


def half_offsets(jacobian: np.ndarray, residuals: np.ndarray, robust_scale: float, offset_s: float,
                 sigma_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The offset (2,) s over each half of the increments, one weighted Gauss-Newton step on all seven
    unknowns from the whole recording's solution, and their 1-sigma (2,): sigma_s scaled by the share
    of the offset's information each half holds. jacobian (3K, 7), residuals (3K,) whitened."""
    w = 1.0 / np.sqrt(1.0 + (residuals / robust_scale) ** 2)

    def marginal_information(H):
        return 1.0 / max(float(np.linalg.pinv(H)[6, 6]), 1e-300)

    whole = marginal_information((jacobian * w[:, None]).T @ jacobian)
    rows = len(residuals) // 3
    offsets, sigmas = [], []
    for part in np.array_split(np.arange(rows), 2):
        i = (3 * part[:, None] + np.arange(3)).ravel()
        Jw = jacobian[i] * w[i, None]
        H = Jw.T @ jacobian[i]
        step = -np.linalg.pinv(H) @ (Jw.T @ residuals[i])
        offsets.append(offset_s + step[6])
        sigmas.append(sigma_s * np.sqrt(whole / marginal_information(H)))
    return np.array(offsets), np.array(sigmas)


def offset_scale_factor(fit: RotationFit) -> float:
    """sqrt(chi-square) of the two halves' offsets about their weighted mean (1 dof), at least 1.

    The hand-eye model holds one offset for the whole recording; where the halves disagree beyond
    their sigmas (EuRoC V1_02 against its Vicon reference: +1.76 and +0.61 ms, 0.24 and 0.15 ms each)
    the clocks drift or the reference's timing varies, and the one offset's sigma is scaled by this
    factor (the Birge ratio) so that it covers the spread."""
    d, s = fit.half_offsets_s, fit.half_sigmas_s
    if not (np.all(np.isfinite(d)) and np.all(s > 0)):
        return 1.0
    mean = float(np.sum(d / s**2) / np.sum(1.0 / s**2))
    return float(max(1.0, np.sqrt(np.sum((d - mean) ** 2 / s**2))))


def numeric_jacobian(fun, x: np.ndarray, steps) -> np.ndarray:
    """Central differences of fun (R^n -> R^m) at x: (m, n)."""
    cols = []
    for i, h in enumerate(steps):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((fun(x + e) - fun(x - e)) / (2 * h))
    return np.column_stack(cols)


def correlation_length(res: np.ndarray, max_lag: int) -> float:
    """Effective number of consecutive residual rows (K, 3) that carry one row's information:
    1 + 2 sum of the autocorrelation over lags 1..max_lag (at least 1). Overlapping windows and
    slowly varying errors make neighbouring residuals alike; counting them as independent would
    make every sigma look better than the data supports."""
    r = res - np.median(res, axis=0)
    r = np.clip(r, -5 * _robust_sigma(res), 5 * _robust_sigma(res))
    denom = float(np.sum(r * r))
    if denom <= 0 or len(r) < 4:
        return 1.0
    lags = range(1, min(max_lag, len(r) // 2) + 1)
    rho = [float(np.sum(r[l:] * r[:-l])) / denom for l in lags]
    return float(max(1.0, 1.0 + 2.0 * sum(rho)))


def _robust_sigma(res: np.ndarray) -> float:
    """Per-component sigma from the median absolute deviation of (K, 3) residuals."""
    return float(max(1.4826 * np.median(np.abs(res - np.median(res, axis=0))), 1e-6))
