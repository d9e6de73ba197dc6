"""Small synthetic occupancy grids for planner tests and benchmarks: a maze and orchard rows."""

from __future__ import annotations

import numpy as np

from datasets.records import OccupancyGrid


def maze_grid(n_cells: int = 12, corridor_px: int = 6, wall_px: int = 2, seed: int = 0,
              resolution_m: float = 0.25, loops: float = 0.15) -> OccupancyGrid:
    """A maze of `n_cells` x `n_cells` rooms (randomised depth-first carving, plus a share `loops` of extra
    openings so that several routes compete, as in the paper's planner comparison grid)."""
    rng = np.random.default_rng(seed)
    pitch = corridor_px + wall_px
    size = n_cells * pitch + wall_px
    occ = np.full((size, size), OccupancyGrid.OCCUPIED, dtype=np.int8)

    def room(r, c):
        r0, c0 = wall_px + r * pitch, wall_px + c * pitch
        return r0, c0

    for r in range(n_cells):
        for c in range(n_cells):
            r0, c0 = room(r, c)
            occ[r0:r0 + corridor_px, c0:c0 + corridor_px] = 0
    seen = np.zeros((n_cells, n_cells), dtype=bool)
    stack = [(0, 0)]
    seen[0, 0] = True

    def open_wall(a, b):
        (r1, c1), (r2, c2) = a, b
        ra, ca = room(min(r1, r2), min(c1, c2))
        if r1 != r2:
            occ[ra + corridor_px:ra + pitch, ca:ca + corridor_px] = 0
        else:
            occ[ra:ra + corridor_px, ca + corridor_px:ca + pitch] = 0

    while stack:  # carving a maze is set-up, not a hot path: one step per room
        r, c = stack[-1]
        options = [(r + dr, c + dc) for dr, dc in ((1, 0), (-1, 0), (0, 1), (0, -1))
                   if 0 <= r + dr < n_cells and 0 <= c + dc < n_cells and not seen[r + dr, c + dc]]
        if not options:
            stack.pop()
            continue
        nxt = options[rng.integers(len(options))]
        open_wall((r, c), nxt)
        seen[nxt] = True
        stack.append(nxt)
    for _ in range(int(loops * n_cells * n_cells)):
        r, c = rng.integers(n_cells - 1, size=2)
        open_wall((r, c), (r + 1, c) if rng.random() < 0.5 else (r, c + 1))
    return OccupancyGrid(occ, resolution_m)


def orchard_grid(width_m: float = 50.0, height_m: float = 50.0, resolution_m: float = 0.05,
                 row_spacing_m: float = 4.0, tree_spacing_m: float = 2.0, trunk_radius_m: float = 0.25,
                 headland_m: float = 5.0, seed: int = 0, jitter_m: float = 0.1) -> OccupancyGrid:
    """Tree rows along x, `row_spacing_m` apart, with free headlands at both ends and a border wall."""
    rng = np.random.default_rng(seed)
    rows, cols = int(round(height_m / resolution_m)), int(round(width_m / resolution_m))
    ys = np.arange(row_spacing_m, height_m - row_spacing_m / 2, row_spacing_m)
    xs = np.arange(headland_m, width_m - headland_m + 1e-9, tree_spacing_m)
    tx, ty = np.meshgrid(xs, ys)
    centres = np.column_stack([tx.ravel(), ty.ravel()]) + rng.normal(0, jitter_m, (tx.size, 2))
    yy, xx = (np.mgrid[0:rows, 0:cols] + 0.5) * resolution_m
    occ = np.zeros((rows, cols), dtype=np.int8)
    # Trees are few (hundreds): stamp each one's square neighbourhood instead of a full-grid test.
    r_px = int(np.ceil(trunk_radius_m / resolution_m)) + 1
    for cx, cy in centres:
        c0, r0 = int(cx / resolution_m), int(cy / resolution_m)
        rs, cs = slice(max(r0 - r_px, 0), r0 + r_px + 1), slice(max(c0 - r_px, 0), c0 + r_px + 1)
        inside = (xx[rs, cs] - cx) ** 2 + (yy[rs, cs] - cy) ** 2 <= trunk_radius_m ** 2
        occ[rs, cs][inside] = OccupancyGrid.OCCUPIED
    occ[[0, -1], :] = OccupancyGrid.OCCUPIED
    occ[:, [0, -1]] = OccupancyGrid.OCCUPIED
    return OccupancyGrid(occ, resolution_m)
