"""Joint refinement of the rotation with the lever arm, accelerometer bias and gravity.

The gyro alone leaves the rotation about the one axis a planar drive turns around undetermined;
the accelerations (starts, stops, centripetal) fix it, so the final rotation uses both: the
hand-eye residuals of `rotation.py` (gyro bias and time offset held at their fit) and the
second-difference residuals of `translation.py`, each whitened by the noise it shows. Gravity
keeps its known magnitude (two angles), which separates it from the accelerometer bias.
Parameters x = (phi (3), p (3), b_a (3), gravity angles (2)), R_LI = R0 Exp(phi); a basis
`free` (11, m) restricts them to the directions the data determines, the others stay at `x0`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from calibration.rotation import _residuals, _robust_sigma, correlation_length, numeric_jacobian
from calibration.sandwich import bartlett_meat, sandwich_information, window_scores
from calibration.translation import LeverArmWindows
from datasets.transforms import exp_so3

N_PARAMS = 11


@dataclass(frozen=True)
class JointFit:
    R_lidar_imu: np.ndarray
    p_m: np.ndarray
    accel_bias_mps2: np.ndarray
    gravity_mps2: np.ndarray      # (3,) in the pose stream's world frame
    x: np.ndarray                 # (11,) parameters
    jacobian_accel: np.ndarray    # (3W, 11) whitened accel residuals
    information_accel: np.ndarray  # (11, 11) the accelerations' sandwich information (sandwich.py)
    jacobian_gyro: np.ndarray     # (3K, 11) whitened gyro residuals (only phi columns nonzero)
    sigma_accel_mps: float
    residuals_accel: np.ndarray   # (W, 3)


class Joint:
    def __init__(self, windows: LeverArmWindows, poses_dR: np.ndarray, imu_dR: np.ndarray, R0: np.ndarray,
                 gravity0: np.ndarray, gravity_norm: float, sigma_gyro: float):
        self.w, self.poses_dR, self.imu_dR, self.R0 = windows, poses_dR, imu_dR, R0
        self.g_norm = gravity_norm
        g = gravity0 / np.linalg.norm(gravity0)
        a = np.eye(3)[np.argmin(np.abs(g))]
        e1 = np.cross(g, a)
        e1 /= np.linalg.norm(e1)
        self.g_basis = (g, e1, np.cross(g, e1))
        self.sigma_gyro = sigma_gyro
        self._last_gyro = (None, None)

    def unpack(self, x):
        g, e1, e2 = self.g_basis
        d = g + x[9] * e1 + x[10] * e2
        return self.R0 @ exp_so3(x[:3]), x[3:6], x[6:9], self.g_norm * d / np.linalg.norm(d)

    def accel_residuals(self, x) -> np.ndarray:
        return self.w.residuals(*self.unpack(x))

    def gyro_residuals(self, x) -> np.ndarray:
        key = np.asarray(x[:3], float).tobytes()
        if self._last_gyro[0] != key:  # they depend on the rotation only: steps in the others reuse them
            self._last_gyro = (key, _residuals(self.poses_dR, self.imu_dR, self.R0 @ exp_so3(x[:3])))
        return self._last_gyro[1]

    def fit(self, x0: np.ndarray, free: np.ndarray, robust_scale: float, prior_x: np.ndarray | None = None,
            prior_sigma: np.ndarray | None = None) -> JointFit:
        """Robust least squares over x = x0 + free @ z; a weak prior keeps barely-seen directions put."""
        sigma_a = _robust_sigma(self.accel_residuals(x0))

        def fun(z, sa):
            x = x0 + free @ z
            parts = [(self.gyro_residuals(x) / self.sigma_gyro).ravel(), (self.accel_residuals(x) / sa).ravel()]
            if prior_x is not None:
                parts.append((x - prior_x) / prior_sigma)
            return np.concatenate(parts)

        z = np.zeros(free.shape[1])
        for _ in range(2):
            z = least_squares(fun, z, args=(sigma_a,), loss="soft_l1", f_scale=robust_scale, diff_step=1e-7).x
            sigma_a = _robust_sigma(self.accel_residuals(x0 + free @ z))
        x = x0 + free @ z
        steps = np.array([1e-6] * 3 + [1e-5] * 3 + [1e-5] * 3 + [1e-6] * 2)
        J_a = numeric_jacobian(lambda v: (self.accel_residuals(v) / sigma_a).ravel(), x, steps)
        scores, bread = window_scores(J_a, (self.accel_residuals(x) / sigma_a).ravel(), 3, robust_scale)
        # a window shares its poses with those up to 2n centres away
        overlap = correlation_length(self.accel_residuals(x), 4 * self.w.n)
        info_a = sandwich_information(bread, bartlett_meat(scores, 2 * self.w.n), overlap)
        J_g = np.zeros((self.poses_dR.shape[0] * 3, N_PARAMS))
        J_g[:, :3] = numeric_jacobian(lambda v: (self.gyro_residuals(np.r_[v, x[3:]]) / self.sigma_gyro).ravel(), x[:3], steps[:3])
        R, p, b, g = self.unpack(x)
        return JointFit(R, p, b, g, x, J_a, info_a, J_g, sigma_a, self.accel_residuals(x))


def yaw_search(windows: LeverArmWindows, R0: np.ndarray, axis_imu: np.ndarray, steps: int = 36) -> np.ndarray:
    """R0 Exp(psi axis) with the psi whose lever-arm least squares fits best (the one rotation the
    gyro leaves free on a planar drive); coarse grid, then a parabola through the best three."""
    psis = np.linspace(-np.pi, np.pi, steps, endpoint=False)
    cost = np.array([windows.linear_solve(R0 @ exp_so3(psi * axis_imu))[3] for psi in psis])
    i = int(np.argmin(cost))
    c0, c1, c2 = cost[i - 1], cost[i], cost[(i + 1) % steps]
    step = psis[1] - psis[0]
    denom = c0 - 2 * c1 + c2
    psi = psis[i] + (0.5 * step * (c0 - c2) / denom if denom > 0 else 0.0)
    return R0 @ exp_so3(psi * axis_imu)
