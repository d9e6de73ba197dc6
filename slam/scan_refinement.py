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

from slam.motion_model import wrap_angle
from slam.sensor_model import LikelihoodField


def refine_pose(field: LikelihoodField, pose: np.ndarray, endpoints_base: np.ndarray, prior_cov: np.ndarray,
                sigma_m: float, outlier_m: float, iterations: int = 6, min_inliers: int = 10) -> np.ndarray | None:
    """The pose (3,) x, y, yaw in the map frame that best puts endpoints_base (N, 2, base frame)
    onto the map, near `pose` (3,) with prior covariance prior_cov (3, 3); None when fewer than
    min_inliers end points lie within outlier_m of an obstacle."""
    ends = np.asarray(endpoints_base, dtype=np.float64)
    prior = np.asarray(pose, dtype=np.float64)
    info_prior = np.linalg.inv(np.asarray(prior_cov, dtype=np.float64) + 1e-6 * np.eye(3))
    x = prior.copy()
    for _ in range(iterations):
        c, s = np.cos(x[2]), np.sin(x[2])
        # d(end point)/d(yaw): the end point rotated by 90 degrees
        rx, ry = c * ends[:, 0] - s * ends[:, 1], s * ends[:, 0] + c * ends[:, 1]
        d, grad = field.distance_and_gradient(np.column_stack([x[0] + rx, x[1] + ry]))
        inlier = d < outlier_m
        if inlier.sum() < min_inliers:
            return None
        J = np.column_stack([grad[:, 0], grad[:, 1], -grad[:, 0] * ry + grad[:, 1] * rx])[inlier]
        offset = x - prior
        offset[2] = wrap_angle(offset[2])
        H = J.T @ J / sigma_m**2 + info_prior
        g = J.T @ d[inlier] / sigma_m**2 + info_prior @ offset
        step = -np.linalg.solve(H, g)
        x = x + step
        if np.abs(step[:2]).max() < 1e-4 and abs(step[2]) < 1e-4:
            break
    x[2] = wrap_angle(x[2])
    return x
