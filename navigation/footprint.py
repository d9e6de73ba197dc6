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


def distance_to_cells_m(polygon_xy: np.ndarray, centres_xy: np.ndarray, half_cell_m: float) -> np.ndarray:
    """The exact distance (m) from a convex polygon (V, 2), counter-clockwise, to each of M square
    cells (M, 2) centres, half side half_cell_m -> (M,), 0 where they overlap. Disjoint convex shapes
    are nearest at a vertex of one and an edge of the other."""
    h = float(half_cell_m)
    gap = np.abs(polygon_xy[None, :, :] - centres_xy[:, None, :]) - h  # (M, V, 2)
    vertex_to_cell = np.hypot(np.maximum(gap[..., 0], 0.0), np.maximum(gap[..., 1], 0.0)).min(axis=1)
    corners = centres_xy[:, None, :] + h * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    start, edge = polygon_xy, np.roll(polygon_xy, -1, axis=0) - polygon_xy
    rel = corners[:, :, None, :] - start  # (M, 4, V, 2)
    t = np.clip((rel * edge).sum(axis=-1) / (edge * edge).sum(axis=-1), 0.0, 1.0)
    off = rel - t[..., None] * edge
    corner_to_edge = np.hypot(off[..., 0], off[..., 1]).min(axis=(1, 2))
    # Overlap: no separating axis among the polygon's edge normals and the cells' x and y.
    normals = np.column_stack([edge[:, 1], -edge[:, 0]]) / np.hypot(edge[:, 0], edge[:, 1])[:, None]
    axes = np.vstack([normals, np.eye(2)])
    along_polygon, along_cells = polygon_xy @ axes.T, corners @ axes.T  # (V, A), (M, 4, A)
    apart = (along_cells.max(axis=1) < along_polygon.min(axis=0)) | (along_cells.min(axis=1) > along_polygon.max(axis=0))
    return np.where(apart.any(axis=1), np.minimum(vertex_to_cell, corner_to_edge), 0.0)


def polygons_to_cells_m(polygons_xy: np.ndarray, centres_xy: np.ndarray, half_cell_m: float) -> np.ndarray:
    """`distance_to_cells_m` pair by pair: the exact distance (m) from each convex polygon (P, V, 2),
    counter-clockwise, to the square cell (P, 2) of the same index -> (P,), 0 where they overlap."""
    h = float(half_cell_m)
    gap = np.abs(polygons_xy - centres_xy[:, None, :]) - h  # (P, V, 2)
    vertex_to_cell = np.hypot(np.maximum(gap[..., 0], 0.0), np.maximum(gap[..., 1], 0.0)).min(axis=1)
    corners = centres_xy[:, None, :] + h * np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    start, edge = polygons_xy, np.roll(polygons_xy, -1, axis=1) - polygons_xy  # (P, V, 2)
    rel = corners[:, :, None, :] - start[:, None, :, :]  # (P, 4, V, 2)
    t = np.clip((rel * edge[:, None]).sum(axis=-1) / (edge * edge).sum(axis=-1)[:, None], 0.0, 1.0)
    off = rel - t[..., None] * edge[:, None]
    corner_to_edge = np.hypot(off[..., 0], off[..., 1]).min(axis=(1, 2))
    # Overlap: no separating axis among the polygon's edge normals and the cells' x and y.
    normals = np.stack([edge[..., 1], -edge[..., 0]], axis=-1) / np.hypot(edge[..., 0], edge[..., 1])[..., None]
    axes = np.concatenate([normals, np.broadcast_to(np.eye(2), (normals.shape[0], 2, 2))], axis=1)  # (P, A, 2)
    along_polygon = np.einsum("pvk,pak->pva", polygons_xy, axes)
    along_cells = np.einsum("pck,pak->pca", corners, axes)
    apart = (along_cells.max(axis=1) < along_polygon.min(axis=1)) | (along_cells.min(axis=1) > along_polygon.max(axis=1))
    return np.where(apart.any(axis=1), np.minimum(vertex_to_cell, corner_to_edge), 0.0)
