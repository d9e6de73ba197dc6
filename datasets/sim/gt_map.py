"""Ground-truth occupancy of the obstacle height band, rendered from the world's geometry.

A cell is occupied when solid matter lies at its centre anywhere between `min_height_m` and
`max_height_m` above the local ground: a vertical ray up from the band's bottom or down from its
top meets a surface inside the band, or the band's middle lies inside a solid (tall objects whose
surfaces are all outside the band). Everything else inside the ground's extent is free.
"""

from __future__ import annotations

import numpy as np

from datasets.records import OccupancyGrid
from datasets.sim.config import GtMapConfig

_CHUNK = 500_000


def ground_truth_map(world, cfg: GtMapConfig, include_temporary: bool = False, bounds_xy=None,
                     frame: str = "map") -> OccupancyGrid:
    """(H, W) OccupancyGrid over `bounds_xy` (default: inside the fence plus 2 m)."""
    from datasets.sim.open3d_core import open3d
    o3d = open3d()

    res = cfg.resolution_m
    if bounds_xy is None:
        x0, y0, x1, y1 = world.fence_bounds_xy
        bounds_xy = (x0 - 2.0, y0 - 2.0, x1 + 2.0, y1 + 2.0)
    x0, y0, x1, y1 = bounds_xy
    width, height = int(np.ceil((x1 - x0) / res)), int(np.ceil((y1 - y0) / res))
    # Only cells under some solid's footprint box can be occupied: test those alone.
    candidate = np.zeros((height, width), dtype=bool)
    for solid in world.all_solids(include_temporary):
        lo = np.floor((solid.vertices[:, :2].min(axis=0) - (x0, y0)) / res).astype(int)
        hi = np.ceil((solid.vertices[:, :2].max(axis=0) - (x0, y0)) / res).astype(int)
        candidate[max(lo[1], 0):max(hi[1] + 1, 0), max(lo[0], 0):max(hi[0] + 1, 0)] = True
    rows, cols = np.nonzero(candidate)
    x = x0 + (cols + 0.5) * res
    y = y0 + (rows + 0.5) * res
    ground = world.ground.height(x, y)
    scene, _ = world.scene(include_ground=False, include_temporary=include_temporary)
    band = cfg.max_height_m - cfg.min_height_m
    occupied = np.zeros(x.size, dtype=bool)
    for s in range(0, x.size, _CHUNK):
        sl = slice(s, s + _CHUNK)
        n = x[sl].size
        bottom = np.column_stack([x[sl], y[sl], ground[sl] + cfg.min_height_m])
        top = bottom + [0.0, 0.0, band]
        up = np.column_stack([bottom, np.tile([0.0, 0.0, 1.0], (n, 1))]).astype(np.float32)
        down = np.column_stack([top, np.tile([0.0, 0.0, -1.0], (n, 1))]).astype(np.float32)
        hit_up = scene.cast_rays(o3d.core.Tensor(up))["t_hit"].numpy() <= band
        hit_down = scene.cast_rays(o3d.core.Tensor(down))["t_hit"].numpy() <= band
        middle = (bottom + [0.0, 0.0, band / 2]).astype(np.float32)
        inside = scene.compute_occupancy(o3d.core.Tensor(middle)).numpy() > 0.5
        occupied[sl] = hit_up | hit_down | inside
    data = np.full((height, width), OccupancyGrid.FREE, dtype=np.int8)
    data[rows[occupied], cols[occupied]] = OccupancyGrid.OCCUPIED
    return OccupancyGrid(data, res, (x0, y0), frame)
