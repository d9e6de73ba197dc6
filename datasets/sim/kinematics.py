"""Z-Y-X Euler kinematics (R = Rz(yaw) Ry(pitch) Rx(roll)) on stacks of angles, exact derivatives."""

from __future__ import annotations

import numpy as np


def rotation_zyx(yaw, pitch, roll) -> np.ndarray:
    """(N,) angles -> (N, 3, 3) rotations."""
    yaw, pitch, roll = (np.atleast_1d(np.asarray(a, np.float64)) for a in (yaw, pitch, roll))
    cy, sy, cp, sp, cr, sr = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch), np.cos(roll), np.sin(roll)
    R = np.empty(yaw.shape + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


def body_rates(angles, rates, accels) -> tuple[np.ndarray, np.ndarray]:
    """Body angular velocity and acceleration from Euler angles and their derivatives.

    angles, rates, accels : (N, 3) as (yaw, pitch, roll) and first/second time derivatives.
    Returns omega_body (N, 3) rad/s and alpha_body (N, 3) rad/s^2 (derivative of omega_body).
    """
    psi, th, ph = angles.T
    dpsi, dth, dph = rates.T
    ddpsi, ddth, ddph = accels.T
    sth, cth, sph, cph = np.sin(th), np.cos(th), np.sin(ph), np.cos(ph)
    omega = np.column_stack([
        dph - dpsi * sth,
        dth * cph + dpsi * sph * cth,
        -dth * sph + dpsi * cph * cth,
    ])
    alpha = np.column_stack([
        ddph - ddpsi * sth - dpsi * cth * dth,
        ddth * cph - dth * sph * dph + ddpsi * sph * cth + dpsi * (cph * dph * cth - sph * sth * dth),
        -ddth * sph - dth * cph * dph + ddpsi * cph * cth + dpsi * (-sph * dph * cth - cph * sth * dth),
    ])
    return omega, alpha
