"""The robot's footprint: a rectangle centred on base_link, x forward, y left."""

from __future__ import annotations

import numpy as np

from navigation.config import FootprintConfig


def polygon(config: FootprintConfig) -> np.ndarray:
    """(4, 2) corners in the body frame, counter-clockwise from front-left."""
    hx, hy = 0.5 * config.length_m, 0.5 * config.width_m
    return np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])


def outline_points(config: FootprintConfig, spacing_m: float) -> np.ndarray:
    """(P, 2) points every <= spacing_m along the outline, in the body frame. (An obstacle cell can
    only get inside the footprint by crossing the outline, so the inside needs no points.)"""
    corners = polygon(config)
    edges = np.roll(corners, -1, axis=0) - corners
    pieces = []
    for start, edge in zip(corners, edges):  # four edges
        n = max(int(np.ceil(np.hypot(*edge) / spacing_m)), 1)
        pieces.append(start + edge * (np.arange(n) / n)[:, None])
    return np.vstack(pieces)


def transform(points_body: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """points (P, 2) and poses (..., 3) (x, y, yaw) -> (..., P, 2) in the world frame."""
    c, s = np.cos(poses[..., 2])[..., None], np.sin(poses[..., 2])[..., None]
    x = poses[..., 0:1] + c * points_body[:, 0] - s * points_body[:, 1]
    y = poses[..., 1:2] + s * points_body[:, 0] + c * points_body[:, 1]
    return np.stack([x, y], axis=-1)
