"""The ground-truth motion as a smooth continuous-time function of time.

The plant's planar states, sampled from its high-rate integration, are lifted onto the terrain
(z, roll, pitch) and interpolated by quintic splines in (x, y, z, yaw, pitch, roll). Every pose,
velocity, angular rate and specific force the sensors need is evaluated from the same splines
and their analytic derivatives, so that IMU samples integrate back to the ground truth.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import make_interp_spline

from datasets.sim.kinematics import body_rates, rotation_zyx


class Motion:
    """T_map_base(t) on [t0_s, t1_s]; times outside are clamped (the robot stands still there)."""

    def __init__(self, t_s: np.ndarray, xyz_m: np.ndarray, ypr_rad: np.ndarray):
        """t_s (N,) ascending; xyz_m (N, 3); ypr_rad (N, 3) with yaw unwrapped."""
        values = np.column_stack([xyz_m, ypr_rad])
        self.t0_s, self.t1_s = float(t_s[0]), float(t_s[-1])
        self._spline = make_interp_spline(t_s, values, k=5)
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)

    def _eval(self, t_s):
        t = np.clip(np.atleast_1d(np.asarray(t_s, np.float64)), self.t0_s, self.t1_s)
        return self._spline(t)

    def pose(self, t_s) -> np.ndarray:
        """(N,) seconds -> (N, 4, 4) T_map_base."""
        v = self._eval(t_s)
        T = np.zeros((v.shape[0], 4, 4))
        T[:, :3, :3] = rotation_zyx(v[:, 3], v[:, 4], v[:, 5])
        T[:, :3, 3] = v[:, :3]
        T[:, 3, 3] = 1.0
        return T

    def frame_pose(self, t_s, T_base_frame: np.ndarray) -> np.ndarray:
        """(N, 4, 4) T_map_frame of a frame rigidly mounted at T_base_frame (4, 4)."""
        T = self.pose(t_s)
        # One (4N, 4) x (4, 4) product: the same numbers as N stacked 4x4 products, 5x faster.
        return (T.reshape(-1, 4) @ T_base_frame).reshape(T.shape)

    def kinematics(self, t_s):
        """R_map_base (N,3,3), p (N,3), v (N,3), a (N,3) in map, omega_body (N,3), alpha_body (N,3).

        Outside [t0, t1] the derivatives are zero (standing still)."""
        t = np.atleast_1d(np.asarray(t_s, np.float64))
        inside = ((t >= self.t0_s) & (t <= self.t1_s))[:, None]
        tc = np.clip(t, self.t0_s, self.t1_s)
        v0, v1, v2 = self._spline(tc), self._d1(tc) * inside, self._d2(tc) * inside
        R = rotation_zyx(v0[:, 3], v0[:, 4], v0[:, 5])
        omega, alpha = body_rates(v0[:, 3:], v1[:, 3:], v2[:, 3:])
        return R, v0[:, :3], v1[:, :3], v2[:, :3], omega, alpha

    def frame_kinematics(self, t_s, T_base_frame: np.ndarray):
        """Like `kinematics` for a mounted frame: R_map_frame, p, v, a (map), omega and alpha in the frame."""
        R, p, v, a, w, al = self.kinematics(t_s)
        R_bf, r = T_base_frame[:3, :3], T_base_frame[:3, 3]
        wxr = np.cross(w, r)
        p_f = p + R @ r
        v_f = v + np.einsum("nij,nj->ni", R, wxr)
        a_f = a + np.einsum("nij,nj->ni", R, np.cross(al, r) + np.cross(w, wxr))
        return R @ R_bf, p_f, v_f, a_f, w @ R_bf, al @ R_bf
