"""SE(2) poses as (x, y, theta) arrays: composition, relative pose, conversion to 3x3 / 4x4."""

from __future__ import annotations

import numpy as np


def wrap_rad(angle):
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def compose(a_xyt: np.ndarray, b_xyt: np.ndarray) -> np.ndarray:
    """a * b for (..., 3) poses."""
    a, b = np.asarray(a_xyt, np.float64), np.asarray(b_xyt, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    return np.stack([a[..., 0] + c * b[..., 0] - s * b[..., 1], a[..., 1] + s * b[..., 0] + c * b[..., 1],
                     wrap_rad(a[..., 2] + b[..., 2])], axis=-1)


def between(a_xyt: np.ndarray, b_xyt: np.ndarray) -> np.ndarray:
    """a^-1 * b for (..., 3) poses."""
    a, b = np.asarray(a_xyt, np.float64), np.asarray(b_xyt, np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_rad(b[..., 2] - a[..., 2])], axis=-1)


def transform_points(pose_xyt: np.ndarray, points_xy: np.ndarray) -> np.ndarray:
    """Points (M, 2) in the pose's frame -> world (M, 2)."""
    c, s = np.cos(pose_xyt[2]), np.sin(pose_xyt[2])
    return points_xy @ np.array([[c, s], [-s, c]]) + pose_xyt[:2]


def to_matrix3(poses_xyt: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 3, 3) homogeneous SE(2)."""
    p = np.atleast_2d(poses_xyt)
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    T = np.tile(np.eye(3), (len(p), 1, 1))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 0, 2], T[:, 1, 2] = p[:, 0], p[:, 1]
    return T


def to_matrix4(poses_xyt: np.ndarray) -> np.ndarray:
    """(N, 3) -> (N, 4, 4) planar poses in 3D."""
    T3 = to_matrix3(poses_xyt)
    T = np.tile(np.eye(4), (len(T3), 1, 1))
    T[:, :2, :2], T[:, :2, 3] = T3[:, :2, :2], T3[:, :2, 2]
    return T


def from_matrix(T: np.ndarray) -> np.ndarray:
    """(N, 3, 3) or (N, 4, 4) -> (N, 3)."""
    T = np.asarray(T)
    t = T[:, :2, -1]
    return np.column_stack([t, np.arctan2(T[:, 1, 0], T[:, 0, 0])])
