"""The ground: an analytic, seeded height field z = h(x, y) and its triangle mesh.

Analytic so that the robot's z, roll and pitch are smooth functions of its planar position (the
IMU is differentiated from them) and so that "height above the local ground" is exact anywhere.
"""

from __future__ import annotations

import numpy as np

from datasets.sim.config import GroundConfig

_CHUNK = 8192  # points per vectorised block: the (points x 27 bumps) temporaries stay in cache (65536: 1.5-2x slower)
SUPPORT_FACTOR = 2.5  # a bump of radius r reaches out to 2.5 r
_NEIGHBOURS = np.array([(i, j) for i in (-1, 0, 1) for j in (-1, 0, 1)])


class Ground:
    """Height field over the world. Arrays of x, y in metres, any matching shapes."""

    def __init__(self, cfg: GroundConfig, bounds_xy: tuple[float, float, float, float], rng: np.random.Generator):
        self.cfg = cfg
        self.bounds_xy = bounds_xy
        x0, y0, x1, y1 = bounds_xy
        # Three long waves in random directions: the gentle undulation.
        angles = rng.uniform(0, np.pi, 3)
        self._wave_k = (2 * np.pi / (cfg.undulation_wavelength_m * rng.uniform(0.7, 1.4, 3)))[:, None] * np.stack(
            [np.cos(angles), np.sin(angles)], axis=1)
        self._wave_phase = rng.uniform(0, 2 * np.pi, 3)
        self._wave_amp = cfg.undulation_amplitude_m * np.array([0.5, 0.3, 0.2])
        n_bumps = rng.poisson(cfg.bump_count_per_100m2 * (x1 - x0) * (y1 - y0) / 100.0)
        self.bump_xy = np.column_stack([rng.uniform(x0, x1, n_bumps), rng.uniform(y0, y1, n_bumps)])
        self.bump_height_m = cfg.bump_height_m * rng.uniform(0.3, 1.0, n_bumps) * rng.choice([-1.0, 1.0], n_bumps, p=[0.3, 0.7])
        self.bump_radius_m = cfg.bump_radius_m * rng.uniform(0.6, 1.4, n_bumps)
        self._index_bumps()

    def _index_bumps(self) -> None:
        """Bucket the bumps on a grid of their support size, so a point only meets its neighbours."""
        support = SUPPORT_FACTOR * self.bump_radius_m
        self._cell_m = float(support.max()) if support.size else 1.0
        x0, y0, x1, y1 = self.bounds_xy
        self._cells = (int(np.ceil((x1 - x0) / self._cell_m)) + 1, int(np.ceil((y1 - y0) / self._cell_m)) + 1)
        cx, cy = self._cell_of(self.bump_xy[:, 0], self.bump_xy[:, 1]) if support.size else (np.zeros(0, int),) * 2
        flat = cx * self._cells[1] + cy
        per_cell = np.bincount(flat, minlength=self._cells[0] * self._cells[1])
        depth = max(int(per_cell.max(initial=0)), 1)
        table = np.full((self._cells[0] * self._cells[1], depth), len(self.bump_xy), dtype=np.int64)  # pad: a null bump
        order = np.argsort(flat, kind="stable")
        rank = np.arange(order.size) - np.repeat(np.cumsum(per_cell) - per_cell, per_cell)
        table[flat[order], rank] = order
        # A border of empty cells: the 3x3 neighbourhood of any clipped cell never repeats a bump.
        padded = np.pad(table.reshape(self._cells[0], self._cells[1], depth), ((1, 1), (1, 1), (0, 0)),
                        constant_values=len(self.bump_xy))
        # Rows of the padded cells, flat, and each bump's values in arrays of their own: a point's
        # neighbours are gathered with np.take (3-4x faster than fancy indexing, the same values).
        self._table_rows = np.ascontiguousarray(padded.reshape(-1, depth))
        self._neighbour_offsets = (_NEIGHBOURS[:, 0] + 1) * padded.shape[1] + (_NEIGHBOURS[:, 1] + 1)
        self._bump_x = np.append(self.bump_xy[:, 0], 0.0)
        self._bump_y = np.append(self.bump_xy[:, 1], 0.0)
        self._bump_h = np.append(self.bump_height_m, 0.0)
        self._bump_support2 = np.append(support, 1.0) ** 2

    def _cell_of(self, x, y):
        x0, y0 = self.bounds_xy[:2]
        cx = np.clip(np.floor((x - x0) / self._cell_m).astype(np.int64), 0, self._cells[0] - 1)
        cy = np.clip(np.floor((y - y0) / self._cell_m).astype(np.int64), 0, self._cells[1] - 1)
        return cx, cy

    def height(self, x, y) -> np.ndarray:
        """Ground height (m) at (x, y); same shape as the broadcast inputs."""
        x, y = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(y, np.float64))
        shape = x.shape
        x, y = x.reshape(-1), y.reshape(-1)
        out = np.empty_like(x)
        for start in range(0, x.size, _CHUNK):
            out[start:start + _CHUNK] = self._height_flat(x[start:start + _CHUNK], y[start:start + _CHUNK])
        return out.reshape(shape)

    def _height_flat(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        c = self.cfg
        z = c.slope_x * x + c.slope_y * y
        phase = np.outer(x, self._wave_k[:, 0]) + np.outer(y, self._wave_k[:, 1]) + self._wave_phase
        z += np.sin(phase) @ self._wave_amp
        if c.hill_height_m:
            d2 = (x - c.hill_xy[0]) ** 2 + (y - c.hill_xy[1]) ** 2
            z += c.hill_height_m * np.exp(-0.5 * d2 / c.hill_radius_m ** 2)
        if len(self.bump_xy):
            z += self._bumps(x, y)
        return z

    def _bumps(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The bumps' sum at each point: (1 - d^2/R^2)^3 h of each neighbour, smooth, zero outside R.

        Most neighbour slots are the table's padding (a null bump of height 0: its term is +0), so
        the terms are computed for the real neighbours only, with the plain expression's operations,
        and summed in the same (points, slots) layout: the same numbers to the bit, 4-5x faster."""
        cx, cy = self._cell_of(x, y)
        flat = (cx * (self._cells[1] + 2) + cy)[:, None] + self._neighbour_offsets
        near = np.take(self._table_rows, flat, axis=0).reshape(x.size, -1)
        slots = np.flatnonzero(near != len(self.bump_xy))
        bump, point = np.take(near, slots), slots // near.shape[1]
        dx = np.take(x, point) - np.take(self._bump_x, bump)
        dy = np.take(y, point) - np.take(self._bump_y, bump)
        u = np.clip(1.0 - (dx ** 2 + dy ** 2) / np.take(self._bump_support2, bump), 0.0, None)
        terms = np.zeros(near.shape)
        np.put(terms, slots, u ** 3 * np.take(self._bump_h, bump))
        return terms.sum(axis=1)

    def mesh(self) -> tuple[np.ndarray, np.ndarray]:
        """Regular-grid triangle mesh: vertices (V, 3) float64, triangles (T, 3) int32 (read-only:
        built once, every ray-casting scene of the world takes the same)."""
        if getattr(self, "_mesh", None) is None:
            self._mesh = self._build_mesh()
        return self._mesh

    def _build_mesh(self) -> tuple[np.ndarray, np.ndarray]:
        x0, y0, x1, y1 = self.bounds_xy
        res = self.cfg.mesh_resolution_m
        xs = np.linspace(x0, x1, int(np.ceil((x1 - x0) / res)) + 1)
        ys = np.linspace(y0, y1, int(np.ceil((y1 - y0) / res)) + 1)
        gx, gy = np.meshgrid(xs, ys)
        vertices = np.column_stack([gx.ravel(), gy.ravel(), self.height(gx, gy).ravel()])
        nx = xs.size
        i = np.arange(ys.size - 1)[:, None] * nx + np.arange(nx - 1)[None, :]
        i = i.ravel()
        triangles = np.concatenate([np.column_stack([i, i + 1, i + nx + 1]), np.column_stack([i, i + nx + 1, i + nx])])
        triangles = triangles.astype(np.int32)
        vertices.setflags(write=False)
        triangles.setflags(write=False)
        return vertices, triangles
