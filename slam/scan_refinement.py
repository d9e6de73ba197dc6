"""The filter's estimate refined against the map: Gauss-Newton on the distance field.

The particle cloud locates the robot to its own spread (a few centimetres with Nav2's motion
noise and a likelihood flattened for robustness), while a scan of hundreds of beams pins the pose
to the map's resolution. Starting from the best cluster's mean, the beam end points are pulled
onto the nearest obstacles (residual: their distance to it, bilinear in the distance transform),
with the cluster's covariance as a prior so that what the scan does not constrain (along a
corridor or an orchard row) stays where the filter put it. End points far from any obstacle
(people, changed furniture) do not pull.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from slam.motion_model import wrap_angle
from slam.sensor_model import LikelihoodField


@njit(cache=True, nogil=True)
def _normal_equations(dist_flat, width, height, inv_res, origin_x, origin_y, ends, pose, outlier_m):
    """J^T J (3, 3), J^T r (3,) and the inlier count of the end points (N, 2, base frame) at pose
    (3,): residual the distance to the nearest obstacle, bilinear between cell centres of the
    padded distance table (flat, width x height)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    JtJ, Jtr = np.zeros((3, 3)), np.zeros(3)
    inliers = 0
    for k in range(ends.shape[0]):
        rx = c * ends[k, 0] - s * ends[k, 1]
        ry = s * ends[k, 0] + c * ends[k, 1]
        u = min(max((pose[0] + rx - origin_x) * inv_res + 0.5, 0.0), width - 1.0 - 1e-9)
        v = min(max((pose[1] + ry - origin_y) * inv_res + 0.5, 0.0), height - 1.0 - 1e-9)
        c0, r0 = int(u), int(v)
        tu, tv = u - c0, v - r0
        i = r0 * width + c0
        d00, d01, d10, d11 = dist_flat[i], dist_flat[i + 1], dist_flat[i + width], dist_flat[i + width + 1]
        bottom, top = d00 + tu * (d01 - d00), d10 + tu * (d11 - d10)
        d = bottom + tv * (top - bottom)
        if d >= outlier_m:
            continue
        gx = ((1.0 - tv) * (d01 - d00) + tv * (d11 - d10)) * inv_res
        gy = (top - bottom) * inv_res
        J = (gx, gy, -gx * ry + gy * rx)   # d(end point)/d(yaw): the end point turned by 90 deg
        for a in range(3):
            Jtr[a] += J[a] * d
            for b in range(3):
                JtJ[a, b] += J[a] * J[b]
        inliers += 1
    return JtJ, Jtr, inliers


@njit(cache=True, nogil=True)
def _normal_equations_each(dist_flat, width, height, inv_res, origin_x, origin_y, ends, poses, active, outlier_m):
    """`_normal_equations` at each of the poses (P, 3) marked active (P,): (P, 3, 3), (P, 3), (P,)."""
    n = poses.shape[0]
    JtJ, Jtr, inliers = np.zeros((n, 3, 3)), np.zeros((n, 3)), np.zeros(n, np.int64)
    for p in range(n):
        if active[p]:
            JtJ[p], Jtr[p], inliers[p] = _normal_equations(dist_flat, width, height, inv_res, origin_x, origin_y,
                                                           ends, poses[p], outlier_m)
    return JtJ, Jtr, inliers


def refine_pose(field: LikelihoodField, pose: np.ndarray, endpoints_base: np.ndarray, prior_cov: np.ndarray,
                sigma_m: float, outlier_m: float, iterations: int = 6, min_inliers: int = 10) -> np.ndarray | None:
    """The pose (3,) x, y, yaw in the map frame that best puts endpoints_base (N, 2, base frame)
    onto the map, near `pose` (3,) with prior covariance prior_cov (3, 3); None when fewer than
    min_inliers end points lie within outlier_m of an obstacle."""
    ends = np.ascontiguousarray(endpoints_base, dtype=np.float64).reshape(-1, 2)
    prior = np.asarray(pose, dtype=np.float64)
    info_prior = np.linalg.inv(np.asarray(prior_cov, dtype=np.float64) + 1e-6 * np.eye(3))
    height, width = field.dist_m.shape
    inv_res = 1.0 / field.grid.resolution_m
    ox, oy = float(field.grid.origin_xy[0]), float(field.grid.origin_xy[1])
    x = prior.copy()
    for _ in range(iterations):
        JtJ, Jtr, inliers = _normal_equations(field.dist_flat_m, width, height, inv_res, ox, oy, ends, x, outlier_m)
        if inliers < min_inliers:
            return None
        offset = x - prior
        offset[2] = wrap_angle(offset[2])
        step = -np.linalg.solve(JtJ / sigma_m**2 + info_prior, Jtr / sigma_m**2 + info_prior @ offset)
        x = x + step
        if np.abs(step[:2]).max() < 1e-4 and abs(step[2]) < 1e-4:
            break
    x[2] = wrap_angle(x[2])
    return x


def refine_poses(field: LikelihoodField, poses: np.ndarray, endpoints_base: np.ndarray, prior_cov: np.ndarray,
                 sigma_m: float, outlier_m: float, iterations: int = 6, min_inliers: int = 10) -> np.ndarray:
    """`refine_pose` of each of the poses (P, 3) at once, each near itself: (P, 3), a pose with too
    few inliers (refine_pose's None) given back as it was. The same steps as one pose at a time,
    in one compiled pass and one solve per iteration instead of one per pose."""
    ends = np.ascontiguousarray(endpoints_base, dtype=np.float64).reshape(-1, 2)
    prior = np.array(poses, dtype=np.float64).reshape(-1, 3)
    info_prior = np.linalg.inv(np.asarray(prior_cov, dtype=np.float64) + 1e-6 * np.eye(3))
    height, width = field.dist_m.shape
    inv_res = 1.0 / field.grid.resolution_m
    ox, oy = float(field.grid.origin_xy[0]), float(field.grid.origin_xy[1])
    x = prior.copy()
    active = np.ones(len(x), dtype=np.bool_)
    failed = np.zeros(len(x), dtype=np.bool_)
    for _ in range(iterations):
        if not active.any():
            break
        JtJ, Jtr, inliers = _normal_equations_each(field.dist_flat_m, width, height, inv_res, ox, oy, ends, x,
                                                   active, outlier_m)
        failed |= active & (inliers < min_inliers)
        active &= ~failed
        idx = np.flatnonzero(active)
        offset = x[idx] - prior[idx]
        offset[:, 2] = wrap_angle(offset[:, 2])
        rhs = Jtr[idx] / sigma_m**2 + (info_prior @ offset[..., None])[..., 0]   # refine_pose's products, bit for bit
        step = -np.linalg.solve(JtJ[idx] / sigma_m**2 + info_prior, rhs[..., None])[..., 0]
        x[idx] = x[idx] + step
        active[idx] = ~((np.abs(step[:, :2]).max(axis=1) < 1e-4) & (np.abs(step[:, 2]) < 1e-4))
    x[:, 2] = wrap_angle(x[:, 2])
    return np.where(failed[:, None], prior, x)
