"""Closed triangle meshes of the primitives the world is made of (numpy only).

Every mesh is watertight (the ground-truth map tests inside/outside by ray parity).
Returns vertices (V, 3) float64 and triangles (T, 3) int32.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def cylinder(radius_m: float, height_m: float, segments: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Upright cylinder, base centre at the origin."""
    a = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.column_stack([radius_m * np.cos(a), radius_m * np.sin(a)])
    bottom = np.column_stack([ring, np.zeros(segments)])
    top = np.column_stack([ring, np.full(segments, height_m)])
    vertices = np.vstack([bottom, top, [[0, 0, 0], [0, 0, height_m]]])
    i = np.arange(segments)
    j = (i + 1) % segments
    cb, ct = 2 * segments, 2 * segments + 1
    sides = np.concatenate([np.column_stack([i, j, j + segments]), np.column_stack([i, j + segments, i + segments])])
    caps = np.concatenate([np.column_stack([np.full(segments, cb), j, i]),
                           np.column_stack([np.full(segments, ct), i + segments, j + segments])])
    return vertices, np.concatenate([sides, caps]).astype(np.int32)


def box(size_xyz_m) -> tuple[np.ndarray, np.ndarray]:
    """Axis-aligned box centred at the origin in x, y, resting on z = 0."""
    sx, sy, sz = size_xyz_m
    corners = np.array([[x, y, z] for z in (0, 1) for y in (0, 1) for x in (0, 1)], dtype=np.float64)
    vertices = (corners - [0.5, 0.5, 0.0]) * [sx, sy, sz]
    faces = np.array([
        [0, 2, 3], [0, 3, 1], [4, 5, 7], [4, 7, 6],   # bottom, top
        [0, 1, 5], [0, 5, 4], [2, 6, 7], [2, 7, 3],   # -y, +y
        [0, 4, 6], [0, 6, 2], [1, 3, 7], [1, 7, 5],   # -x, +x
    ], dtype=np.int32)
    return vertices, faces


@lru_cache(maxsize=8)
def sphere(rings: int = 8, segments: int = 12) -> tuple[np.ndarray, np.ndarray]:
    """Unit UV sphere centred at the origin (read-only arrays, shared: every canopy lobe starts from it)."""
    polar = np.linspace(0, np.pi, rings + 1)[1:-1]
    a = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    p, q = np.meshgrid(polar, a, indexing="ij")
    body = np.column_stack([(np.sin(p) * np.cos(q)).ravel(), (np.sin(p) * np.sin(q)).ravel(), np.cos(p).ravel()])
    vertices = np.vstack([[[0, 0, 1]], body, [[0, 0, -1]]])
    south = vertices.shape[0] - 1
    i = np.arange(segments)
    j = (i + 1) % segments
    tris = [np.column_stack([np.zeros(segments, int), 1 + i, 1 + j])]
    for r in range(rings - 2):
        a0, a1 = 1 + r * segments, 1 + (r + 1) * segments
        tris += [np.column_stack([a0 + i, a1 + i, a1 + j]), np.column_stack([a0 + i, a1 + j, a0 + j])]
    last = 1 + (rings - 2) * segments
    tris.append(np.column_stack([np.full(segments, south), last + j, last + i]))
    triangles = np.concatenate(tris).astype(np.int32)
    vertices.setflags(write=False)
    triangles.setflags(write=False)
    return vertices, triangles


def blob(radii_m, roughness: float, rng: np.random.Generator, rings: int = 8, segments: int = 12):
    """An irregular ellipsoid: the unit sphere scaled by `radii_m` (3,) with random radial lobes."""
    vertices, triangles = sphere(rings, segments)
    directions = rng.normal(size=(4, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    bumps = np.cos(3.0 * vertices @ directions.T + rng.uniform(0, 2 * np.pi, 4)) @ rng.uniform(-1, 1, 4)
    scale = 1.0 + roughness * bumps / 2.0
    return vertices * scale[:, None] * np.asarray(radii_m), triangles


def place(vertices: np.ndarray, xyz, yaw_rad: float = 0.0) -> np.ndarray:
    """Rotate about z by `yaw_rad`, then translate to `xyz`."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return vertices @ R.T + np.asarray(xyz, dtype=np.float64)
