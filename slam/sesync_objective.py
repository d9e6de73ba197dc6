"""The SE-Sync objective of a pose graph (Rosen et al., IJRR 2019), to compare with its published optima.

    F = sum_ij kappa_ij ||R_j - R_i R~_ij||_F^2 + tau_ij ||t_j - t_i - R_i t~_ij||^2

with isotropic weights derived from each edge's information as SE-Sync's g2o reader does:
2D: tau = 2 / tr(Sigma_t), kappa = I_theta_theta; 3D: tau = 3 / tr(Sigma_t),
kappa = 3 / (2 tr(Sigma_R)), where Sigma_t, Sigma_R invert the translation and rotation blocks
of the information matrix.
"""

from __future__ import annotations

import numpy as np


def sesync_weights(information: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M, k, k) information over (translation, rotation) -> kappa (M,), tau (M,)."""
    information = np.asarray(information, dtype=float)
    k = information.shape[1]
    d = 2 if k == 3 else 3
    cov_t = np.linalg.inv(information[:, :d, :d])
    tau = d / np.trace(cov_t, axis1=1, axis2=2)
    if d == 2:
        kappa = information[:, 2, 2].copy()
    else:
        cov_R = np.linalg.inv(information[:, 3:, 3:])
        kappa = 3.0 / (2.0 * np.trace(cov_R, axis1=1, axis2=2))
    return kappa, tau


def sesync_residual_terms(poses: np.ndarray, edge_indices: np.ndarray, measurements: np.ndarray,
                          kappa: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-edge rotation and translation terms (M,), (M,) of F (weights included).

    poses : (N, d+1, d+1) T_world_vertex; edge_indices : (M, 2) rows of `poses`;
    measurements : (M, d+1, d+1) T~_i_j.
    """
    d = poses.shape[1] - 1
    Ri, Rj = poses[edge_indices[:, 0], :d, :d], poses[edge_indices[:, 1], :d, :d]
    ti, tj = poses[edge_indices[:, 0], :d, d], poses[edge_indices[:, 1], :d, d]
    R_meas, t_meas = measurements[:, :d, :d], measurements[:, :d, d]
    rotation = kappa * np.sum((Rj - Ri @ R_meas) ** 2, axis=(1, 2))
    translation = tau * np.sum((tj - ti - np.einsum("mab,mb->ma", Ri, t_meas)) ** 2, axis=1)
    return rotation, translation


def sesync_objective(poses: np.ndarray, edge_indices: np.ndarray, measurements: np.ndarray,
                     information: np.ndarray) -> float:
    """F of the module docstring at `poses` (N, d+1, d+1)."""
    kappa, tau = sesync_weights(information)
    rotation, translation = sesync_residual_terms(poses, edge_indices, measurements, kappa, tau)
    return float(rotation.sum() + translation.sum())
