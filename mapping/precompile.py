"""Compile the grid's kernels into numba's cache (run by `make setup`), so the first `orchard-map`
after installation loads them instead of spending seconds compiling.

One small 3D cloud through `MapBuilder.add_cloud` (the height band, the virtual scan, the fan and
lines, the cell update: the types `orchard-map` passes), one planar scan, the PointCloud2
decoder's pass over the points, and the cleanup of a small 1 cm map (the working grid's passes).

Run: python -m mapping.precompile  (prints what it did per kernel: loaded or compiled)
"""

from __future__ import annotations

import json

import numpy as np
from numba.core.registry import CPUDispatcher

from datasets.numba_cache import warm_up


def precompile() -> dict[str, str]:
    from datasets import pointcloud
    from datasets.records import LaserScan2D
    from mapping import beams, projection, raycast, working_grid
    from mapping.builder import MapBuilder
    from mapping.cleanup import clean_map

    rng = np.random.default_rng(0)
    angles = rng.uniform(-np.pi, np.pi, 2000)
    ranges = rng.uniform(1.0, 10.0, 2000)
    cloud = np.column_stack([ranges * np.cos(angles), ranges * np.sin(angles), rng.uniform(-0.5, 1.5, 2000)])
    pose = np.eye(4)

    def run():
        builder = MapBuilder()
        builder.add_cloud(cloud, pose, pose)
        builder.add_laser_scan(LaserScan2D(0, -np.pi / 2, np.pi / 180, np.full(181, 4.0), 0.1, 30.0), pose)
        pointcloud._returns(np.empty((cloud.shape[0], 3)))  # the (N, 3) float64 array the decoder fills
        projection.load_far_fill()  # the small cloud has no far points
        fine = _fine_map(rng)
        hits = np.where(fine.data == 100, 9, 0).astype(np.uint8)  # as clean_files passes them, clipped
        clean_map(fine, trajectory_xy=np.array([[0.2, 1.0], [3.8, 1.0]]), hits=hits)

    kernels = {name: getattr(raycast, name) for name in ("window_cells", "fan_pixels", "draw_beams", "mark_hits",
                                                         "mask_runs", "apply_runs")}
    kernels.update({"all_finite": beams._all_finite, "condense": beams._condense, "returns": pointcloud._returns,
                    "fill_far": projection._fill_far, "cells_read": projection._cells_read})
    kernels.update({name: value for name, value in vars(working_grid).items()  # _block_bits runs inside them
                    if isinstance(value, CPUDispatcher) and name != "_block_bits"})
    return warm_up(kernels, run)


def _fine_map(rng: np.random.Generator):
    """A 4 m x 4 m map at 1 cm: free inside an unknown border, trunks, speckle and unknown holes."""
    from datasets.records import OccupancyGrid

    data = np.full((400, 400), -1, np.int8)
    data[20:380, 20:380] = 0
    for r, c in rng.integers(40, 360, (12, 2)):
        data[r - 6:r + 6, c - 6:c + 6] = 100
    for r, c in rng.integers(40, 360, (30, 2)):
        data[r, c] = 100
        data[r + 3:r + 5, c + 3:c + 5] = -1
    return OccupancyGrid(data, 0.01)


def main() -> None:
    print(json.dumps(precompile()))


if __name__ == "__main__":
    main()
