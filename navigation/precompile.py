"""Compile the local controller's kernels into numba's cache (run by `make setup`), so the first
`orchard-navigate` after installation loads them instead of spending seconds compiling.
(The planner's search kernels have their own step: `navigation.planners.precompile`.)

One DWA control step on a small map with an obstacle beside the path: the rollouts and their
footprint look-up, the curve cost and the guide nodes' passes, with the types `orchard-navigate` passes;
the obstacle layer's ray clearing; and one scan of the map world's planar laser (`orchard-navigate --sim`).

Run: python -m navigation.precompile  (prints what it did per kernel: loaded or compiled)
"""

from __future__ import annotations

import json

import numpy as np

from datasets.numba_cache import warm_up


def precompile() -> dict[str, str]:
    from datasets.records import OccupancyGrid
    from navigation import guide_nodes, map_world, obstacle_layer, rollout_lookup
    from navigation.config import CostmapConfig, DwaConfig, FootprintConfig
    from navigation.costmaps import LayeredCostmap
    from navigation.dwa import Dwa

    data = np.zeros((80, 80), np.int8)
    data[36:44, 50:54] = 100
    layered = LayeredCostmap(OccupancyGrid(data, 0.05), CostmapConfig(), FootprintConfig())
    local = layered.local_costmap((2.0, 2.0))
    dwa = Dwa(DwaConfig(), FootprintConfig())
    path = np.column_stack([np.linspace(1.0, 3.5, 26), np.full(26, 2.0)])
    world = map_world.MapWorld(OccupancyGrid(data, 0.05))

    def run():
        dwa.command(np.array([1.2, 2.0, 0.05]), (0.5, 0.0), local, path, (3.5, 2.0, 0.0))
        dwa.clearance_m(np.array([[[1.2, 2.0, 0.0]]]), local)  # the pose check
        world.scan(np.array([1.2, 2.0, 0.05]))
        layered.obstacles.update_xy(np.array([[2.5, 2.0], [2.0, 3.0]]), np.array([1.2, 2.0]))  # a scan's ray clearing

    kernels = {name: getattr(rollout_lookup, name) for name in ("_lookup", "_arcs", "_curves")}
    kernels.update({name: getattr(guide_nodes, name) for name in ("_cell_values", "_centre_costs", "_slide")})
    kernels["_march"] = map_world._march
    kernels["_clear_rays"] = obstacle_layer._clear_rays
    return warm_up(kernels, run)


def main() -> None:
    print(json.dumps(precompile()))


if __name__ == "__main__":
    main()
