"""Gauss-Newton refinement of a 2D scan pose, point-to-line on a submap's points and normals.

The correlative search lands within a cell and an angle step of the optimum; this step finds it
to sub-centimetre on straight walls. Residual of scan point p at pose T: n_q . (T p - q), q its
nearest submap point within `max_distance_m`, n_q the normal there; Huber weights. A prior on
the pose (the search result, or odometry) keeps directions the walls do not observe (a corridor's
length) where they were. The Gauss-Newton Hessian at convergence, over beams counted as one per
normal neighbourhood, is the match's information.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

# A submap normal is fitted to this many points, and the scan points paired within that support
# share its error: the beams are counted as one per neighbourhood, not as independent.
NORMAL_NEIGHBOURS = 8


@dataclass(frozen=True)
class PointsWithNormals:
    """A submap for refinement: points (K, 2) world, normals (K, 2) unit, tree over the points."""

    points_xy: np.ndarray
    normals_xy: np.ndarray
    tree: cKDTree


def with_normals(points_xy: np.ndarray, neighbours: int = NORMAL_NEIGHBOURS) -> PointsWithNormals:
    """Normals by PCA over each point's `neighbours` nearest points."""
    tree = cKDTree(points_xy)
    k = min(neighbours, len(points_xy))
    _, idx = tree.query(points_xy, k=k)
    nb = points_xy[idx.reshape(len(points_xy), -1)]
    centred = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("kni,knj->kij", centred, centred)
    _, vecs = np.linalg.eigh(cov)
    return PointsWithNormals(points_xy, vecs[:, :, 0], tree)


@dataclass(frozen=True)
class Refinement:
    """pose_xyt (3,); information (3, 3) over (x, y, theta) in the pose's own frame (the tangent
    space of a between factor's error), the prior left out, neighbouring beams counted as one
    (`NORMAL_NEIGHBOURS`); inlier_share : the scan points within `max_distance_m` of the submap;
    rms_m : their residual RMS."""

    pose_xyt: np.ndarray
    information: np.ndarray
    inlier_share: float
    rms_m: float


def refine_pose(submap: PointsWithNormals, points_xy: np.ndarray, guess_xyt: np.ndarray,
                prior_xyt: np.ndarray, prior_sigma: np.ndarray, max_distance_m: float = 0.3,
                huber_m: float = 0.03, point_sigma_m: float = 0.03, iterations: int = 10) -> Refinement:
    """Refine the pose of scan points (M, 2, sensor frame) from `guess_xyt` (3,), with a Gaussian
    prior of `prior_sigma` (3,) (m, m, rad) at `prior_xyt` (3,)."""
    pose = np.asarray(guess_xyt, np.float64).copy()
    prior_info = np.diag(1.0 / np.asarray(prior_sigma, np.float64) ** 2)
    H_scan = np.zeros((3, 3))
    inliers, rms = np.zeros(len(points_xy), bool), 0.0
    for _ in range(iterations):  # a handful of Gauss-Newton steps
        c, s = np.cos(pose[2]), np.sin(pose[2])
        R = np.array([[c, -s], [s, c]])
        world = points_xy @ R.T + pose[:2]
        dist, idx = submap.tree.query(world, distance_upper_bound=max_distance_m)
        inliers = np.isfinite(dist)
        if inliers.sum() < 3:
            break
        q, n = submap.points_xy[idx[inliers]], submap.normals_xy[idx[inliers]]
        w_pts = world[inliers]
        r = np.einsum("ki,ki->k", n, w_pts - q)
        dR_p = (points_xy[inliers] @ np.array([[-s, -c], [c, -s]]).T)
        J = np.column_stack([n[:, 0], n[:, 1], np.einsum("ki,ki->k", n, dR_p)])
        w = np.minimum(1.0, huber_m / np.maximum(np.abs(r), 1e-12)) / point_sigma_m ** 2
        H_scan = J.T @ (J * w[:, None])
        g = J.T @ (w * r)
        e_prior = pose - prior_xyt
        e_prior[2] = np.arctan2(np.sin(e_prior[2]), np.cos(e_prior[2]))
        step = np.linalg.solve(H_scan + prior_info, -(g + prior_info @ e_prior))
        pose += step
        rms = float(np.sqrt(np.mean(r ** 2)))
        if np.abs(step[:2]).max() < 1e-4 and abs(step[2]) < 1e-5:
            break
    information = body_information(H_scan, pose[2]) / NORMAL_NEIGHBOURS
    return Refinement(pose, information, float(inliers.mean()) if len(inliers) else 0.0, rms)


def body_information(H_world: np.ndarray, theta_rad: float) -> np.ndarray:
    """(3, 3) information of a pose over world (x, y, theta) increments -> over increments in the
    pose's own frame: a world step is R(theta) times a body one."""
    c, s = np.cos(theta_rad), np.sin(theta_rad)
    G = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return G.T @ H_world @ G
