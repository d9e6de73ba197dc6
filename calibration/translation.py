"""Lever arm, accelerometer bias and gravity from second differences of positions.

Chosen over a batch graph with preintegrated IMU factors because the problem is then linear in
the lever arm p (IMU origin in the LiDAR frame), the accelerometer bias b_a and gravity g: no
velocities, no initial guess for them, a closed-form start, and an information matrix per window
that states directly what the motion excites. For three pose times t0 < t1 < t2 the second
divided difference of the IMU's world position equals the hat-kernel integral of its world
acceleration:

    (x2 - x1)/(t2 - t1) - (x1 - x0)/(t1 - t0) = int K(s) (R_wI(s) (f(s) - b_a) + g) ds,
    x(t) = p_wL(t) + R_wL(t) p,   K rising 0..1 on [t0, t1], falling 1..0 on [t1, t2],

with the IMU orientation R_wI(s) = R_wL(t_k) R_LI dR_I(t_k -> s) anchored at the pose that starts
each interval (gyro integrated with its bias and the time offset of `rotation.py`). The lever arm
enters through the rotation of the sensor, so it is seen only in the directions the rotations
excite: for planar driving the vertical component stays undetermined, which the information says.
Neighbouring windows share most of their samples: once `weigh` has measured how (`window_noise`),
every fit weights them by the inverse of that correlation.
"""

from __future__ import annotations

import numpy as np

from calibration.gyro import integrate, substeps_for
from calibration.streams import ImuStream, PoseStream
from calibration.window_noise import WindowNoise, estimate_noise

# Weight of the accelerometer bias's pull to 0 in the linear solve, relative to its columns: 0.1 and
# 1 give the same start on the planar calibration drive (bias within 0.08 m/s^2 of the truth).
BIAS_RIDGE = 0.1
# Stretches of the recording left out in turn to see whether the parts agree on the lever arm (at most)
DISAGREEMENT_BLOCKS = 8


class LeverArmWindows:
    """The windows of one recording: everything that does not depend on R_LI, p, b_a or g."""

    def __init__(self, poses: PoseStream, imu: ImuStream, gyro_bias_radps: np.ndarray, offset_s: float,
                 window_s: float, substeps_per_sample: float):
        t = poses.t_s
        self.period_s = float(np.median(np.diff(t)))
        n = max(1, int(round(window_s / self.period_s)))
        t0, t1 = t[:-1], t[1:]
        covered = imu.covers(t0 - offset_s, t1 - offset_s)
        M = substeps_for(imu, t0, t1, substeps_per_sample)
        gi = integrate(imu, t0, t1, gyro_bias_radps, offset_s, M, partials=True)
        f = imu.accel_at(gi.tau_s - offset_s)                          # (K-1, M, 3)
        A = np.einsum("kmab,kmb->kma", gi.R_mid, f)
        centres = np.arange(n, len(t) - n)
        gaps = np.r_[0, np.cumsum(~covered)]              # uncovered intervals before each index
        centres = centres[gaps[centres + n] - gaps[centres - n] == 0]
        self.n = n
        self.centres = centres
        W = len(centres)
        lo, mid, hi = t[centres - n], t[centres], t[centres + n]
        S = np.zeros((W, 2 * n, 3))
        T = np.zeros((W, 2 * n, 3, 3))
        Rw = np.zeros((W, 2 * n, 3, 3))
        for j, o in enumerate(range(-n, n)):
            k = centres + o
            tau = gi.tau_s[k]
            if o < 0:
                kernel = (tau - lo[:, None]) / (mid - lo)[:, None]
            else:
                kernel = (hi[:, None] - tau) / (hi - mid)[:, None]
            c = kernel * gi.weights_s[k]
            S[:, j] = np.einsum("wm,wma->wa", c, A[k])
            T[:, j] = np.einsum("wm,wmab->wab", c, gi.R_mid[k])
            Rw[:, j] = poses.R_world_sensor[k]
        # sum_j Rw_j R_LI S_j is linear in R_LI: its coefficients once, so that each evaluation
        # (hundreds in the fits) costs one small contraction instead of 2n matrix products per window
        self.F_coef = np.einsum("wjab,wjc->wabc", Rw, S, optimize=True).reshape(W, 3, 9)           # [w, a, (b, c)]
        self.Mb_coef = np.einsum("wjab,wjcd->wadbc", Rw, T, optimize=True).reshape(W, 3, 3, 9)  # [w, a, d, (b, c)]
        p, R = poses.p_world_sensor, poses.R_world_sensor
        d1, d2 = (mid - lo)[:, None], (hi - mid)[:, None]
        self.d2p = (p[centres + n] - p[centres]) / d2 - (p[centres] - p[centres - n]) / d1
        self.d2R = (R[centres + n] - R[centres]) / d2[:, :, None] - (R[centres] - R[centres - n]) / d1[:, :, None]
        self.gravity_coef = 0.5 * (hi - lo)
        self._last = (None, None)
        self.noise: WindowNoise | None = None
        self._whiten = _unweighted

    def weigh(self, R_lidar_imu: np.ndarray) -> WindowNoise | None:
        """Measure the windows' correlated noise from the residuals of the unweighted linear solve
        at R_lidar_imu, and weight every later fit by it (None, unweighted, when it cannot be told)."""
        self.noise, self._whiten = None, _unweighted
        p, b, g, _ = self.linear_solve(R_lidar_imu)
        noise = estimate_noise(self.residuals(R_lidar_imu, p, b, g), self.centres, self.n, self.period_s)
        if noise is not None:
            self.noise, self._whiten = noise, noise.whitener(self.centres)
        return noise

    def _whitener(self, keep: np.ndarray):
        """The weighting of the windows `keep` (bool (W,)) among themselves."""
        if self.noise is None:
            return _unweighted
        return self._whiten if keep.all() else self.noise.whitener(self.centres[keep])

    def __len__(self) -> int:
        return len(self.centres)

    def forces(self, R_lidar_imu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """F (W, 3): kernel integral of R_wI f; Mb (W, 3, 3): of R_wI (the bias's coefficient)."""
        r = np.asarray(R_lidar_imu, float).reshape(9)
        key = r.tobytes()
        if self._last[0] != key:  # a fit's steps in p, b_a or g keep the rotation: its forces again
            self._last = (key, (self.F_coef @ r, self.Mb_coef @ r))
        return self._last[1]

    def residuals(self, R_lidar_imu, p_m, accel_bias_mps2, gravity_mps2) -> np.ndarray:
        """(W, 3) m/s: positions' second difference minus the IMU's, weighted (`weigh`) to be
        uncorrelated at a lone window's scale."""
        F, Mb = self.forces(R_lidar_imu)
        return self._whiten(self.d2p + self.d2R @ p_m - F + Mb @ accel_bias_mps2 - self.gravity_coef[:, None] * gravity_mps2)

    def linear_solve(self, R_lidar_imu: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """Least squares with gravity free: p (3,), b_a (3,), g (3,) and the RMS residual (m/s).

        The bias is held towards 0 by rows of BIAS_RIDGE times its columns' scale: on a planar drive
        the IMU's vertical barely turns, so the vertical bias and gravity are one unknown, and their
        split, left to noise, can point gravity up (then the fit, which keeps g's magnitude, holds it
        there with a bias of 2 g)."""
        F, Mb = self.forces(R_lidar_imu)
        W = len(self)
        A = self._whiten(np.concatenate([self.d2R, Mb, -self.gravity_coef[:, None, None] * np.eye(3)[None]], axis=2))
        ridge = _bias_ridge(A[:, :, 3:6], 3, 9)
        A, y = A.reshape(3 * W, 9), self._whiten(F - self.d2p).reshape(-1)
        x, *_ = np.linalg.lstsq(np.vstack([A, ridge]), np.r_[y, np.zeros(3)], rcond=None)
        rms = float(np.sqrt(np.mean((A @ x - y) ** 2)))
        return x[:3], x[3:6], x[6:9], rms

    def lever_arm(self, R_lidar_imu: np.ndarray, keep: np.ndarray, p_held_m: np.ndarray,
                  free_dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The linear solve on the windows `keep` (bool (W,)) with p = p_held_m + free_dirs @ z (the
        directions the data does not determine stay where they are held): z (m,) and its plain
        least-squares covariance (m, m) for unit noise, as the white-noise geometry of those windows."""
        F, Mb = self.forces(R_lidar_imu)
        F, Mb, d2R, d2p, gc = F[keep], Mb[keep], self.d2R[keep], self.d2p[keep], self.gravity_coef[keep]
        m = free_dirs.shape[1]
        whiten = self._whitener(keep)
        A = whiten(np.concatenate([d2R @ free_dirs, Mb, -gc[:, None, None] * np.eye(3)[None]], axis=2))
        ridge = _bias_ridge(A[:, :, m:m + 3], m, m + 6)
        A, y = np.vstack([A.reshape(-1, m + 6), ridge]), whiten(F - d2p - d2R @ p_held_m).reshape(-1)
        x, *_ = np.linalg.lstsq(A, np.r_[y, np.zeros(3)], rcond=None)
        return x[:m], np.linalg.pinv(A.T @ A)[:m, :m]


def _unweighted(x: np.ndarray) -> np.ndarray:
    return x


def _bias_ridge(Mb: np.ndarray, first: int, columns: int) -> np.ndarray:
    """(3, columns) rows holding the bias (columns first..first+2) towards 0 at BIAS_RIDGE times
    the scale of its columns Mb (W, 3, 3), as weighted in the fit."""
    ridge = np.zeros((3, columns))
    ridge[:, first:first + 3] = BIAS_RIDGE * np.sqrt(np.mean(np.sum(Mb**2, axis=1))) * np.eye(3)
    return ridge


def block_disagreement(windows: LeverArmWindows, R_lidar_imu: np.ndarray, p_m: np.ndarray, free_dirs: np.ndarray,
                       cov_free: np.ndarray, blocks: int = DISAGREEMENT_BLOCKS) -> float | None:
    """The squared Birge ratio of the lever arm's parts: its shifts when each of `blocks`
    consecutive stretches of windows (each at least a window's span) is left out, against the shifts
    cov_free (m, m), its covariance along free_dirs (3, m), predicts, per degree of freedom (1 where
    they agree); None with fewer than 4 stretches or nothing free.

    The lever arm is seen in the turns' starts, stops and changes of rate: a few of them decide it,
    and an error of the poses or the IMU that lasts through one of them (the LiDAR odometry's, which
    trails the turns) moves it by more than the residuals' sandwich says, which sees how well the
    other windows agree with that turn, not whether the turn itself is right. Left out, a stretch
    should move it by cov(without) - cov(all) (nested least squares): much for a stretch that holds
    much of the information, little for the rest. The stretches' geometry comes from plain least
    squares scaled to cov_free; observed and predicted shifts are summed over the stretches."""
    W = len(windows)
    count = min(blocks, W // (2 * windows.n + 1))
    m = free_dirs.shape[1]
    if count < 4 or m == 0:
        return None
    p_held = p_m - free_dirs @ (free_dirs.T @ p_m)
    idx = np.arange(W)
    z_all, C_all = windows.lever_arm(R_lidar_imu, idx >= 0, p_held, free_dirs)
    S = _sqrtm(cov_free) @ np.linalg.pinv(_sqrtm(C_all))  # S C_all S^T = cov_free
    edges = np.linspace(0, W, count + 1).astype(int)
    observed, predicted = np.zeros((m, m)), np.zeros((m, m))
    for lo, hi in zip(edges[:-1], edges[1:]):
        z, C = windows.lever_arm(R_lidar_imu, (idx < lo) | (idx >= hi), p_held, free_dirs)
        observed += np.outer(z - z_all, z - z_all)
        predicted += S @ (C - C_all) @ S.T
    return float(np.trace(np.linalg.pinv(predicted) @ observed)) / m


def _sqrtm(C: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (C + C.T))
    return (V * np.sqrt(np.maximum(w, 0))) @ V.T
