"""Compile the grid's kernels into numba's cache (run by `make setup`), so the first `orchard-map`
after installation loads them instead of spending seconds compiling.

One small 3D cloud through `MapBuilder.add_cloud` (the height band, the virtual scan, the fan and
lines, the cell update: the types `orchard-map` passes), one planar scan, and the PointCloud2
decoder's pass over the points.

Run: python -m mapping.precompile  (prints what it did per kernel: loaded or compiled)
"""

from __future__ import annotations

import json

import numpy as np

from datasets.numba_cache import warm_up


def precompile() -> dict[str, str]:
    from datasets import pointcloud
    from datasets.records import LaserScan2D
    from mapping import beams, projection, raycast
    from mapping.builder import MapBuilder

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

    kernels = {name: getattr(raycast, name) for name in ("window_cells", "fan_pixels", "draw_beams", "mark_hits",
                                                         "mask_runs", "apply_runs")}
    kernels.update({"all_finite": beams._all_finite, "condense": beams._condense, "returns": pointcloud._returns,
                    "fill_far": projection._fill_far, "cells_read": projection._cells_read})
    return warm_up(kernels, run)


def main() -> None:
    print(json.dumps(precompile()))


if __name__ == "__main__":
    main()
