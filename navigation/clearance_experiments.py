"""How far the robot keeps from what its map did not show: closed-loop runs that report the footprint
clearance along the whole drive (benchmarks/navigation_sim.py and tests run them).

- the corridor of `experiments.py`: a 1 m box on the route that the map does not show, 1.5 m to
  pass on either side (with `gap_m`, the box grows sideways until only that much is left);
- an orchard block (rows 4 m apart, trunks 0.25 m in radius): an unmapped 0.5 m crate in the middle
  of a lane, 1.5 m to the trunks on either side, as in the corridor;
- the temporary obstacle of `experiments.py`: a 0.6 m round obstacle dropped on the path.

Each returns the closed-loop summary plus `clearance_min_m`, `clearance_p5_m` and where the minimum
happened (`clearance_min_xy`, the footprint point nearest the obstacle).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from navigation.config import NavigationConfig
from navigation.drive_clearance import ClearanceTrack
from navigation.experiments import corridor, framed
from navigation.map_world import MapWorld
from navigation.mission import Mission, Waypoint
from navigation.navigate_job import run_navigation
from navigation.synthetic_maps import orchard_grid


def _config(config: NavigationConfig | None, inflation_radius_m: float | None, seed: int,
            max_duration_s: float) -> NavigationConfig:
    cfg = config or NavigationConfig()
    costmap = cfg.costmap if inflation_radius_m is None else dataclasses.replace(
        cfg.costmap, inflation_radius_m=inflation_radius_m)
    return dataclasses.replace(cfg, costmap=costmap, localisation=dataclasses.replace(cfg.localisation, seed=seed),
                               mission=dataclasses.replace(cfg.mission, max_duration_s=max_duration_s))


def _drive(grid, world: MapWorld, mission: Mission, cfg: NavigationConfig, events=None) -> dict:
    track = ClearanceTrack(world)
    summary = run_navigation(grid, mission, cfg, None, world=track, events=events)
    summary.update(track.figures())
    summary["inflation_radius_m"] = cfg.costmap.inflation_radius_m
    return summary


def _box(world: MapWorld, centre_xy, half_size_xy) -> np.ndarray:
    xy = world.grid.grid_to_world(np.stack(np.indices(world.grid.shape), axis=-1))
    return (np.abs(xy[..., 0] - centre_xy[0]) <= half_size_xy[0]) & (np.abs(xy[..., 1] - centre_xy[1]) <= half_size_xy[1])


def corridor_box_trial(inflation_radius_m: float, gap_m: float | None = None, seed: int = 0,
                       config: NavigationConfig | None = None) -> dict:
    """Drive 10 m down the 4 m corridor past an unmapped box (1 m, or leaving `gap_m` either side)."""
    cfg = _config(config, inflation_radius_m, seed, 90.0)
    grid = framed(corridor())
    world = MapWorld(grid, cfg.costmap.occupied_threshold, seed=seed)
    half_width = 0.5 if gap_m is None else 2.0 - gap_m
    world.add_static(_box(world, (7.0, 2.5), (0.5, half_width)))  # in the world, not in the map
    mission = Mission([Waypoint(12.0, 2.5, 0.0)], Waypoint(2.0, 2.5, 0.0))
    return _drive(grid, world, mission, cfg)


def orchard_lane_trial(inflation_radius_m: float, seed: int = 0, config: NavigationConfig | None = None) -> dict:
    """Drive 15 m down the lane of a 20 m x 12 m orchard block (tree rows at y = 4 m and 8 m) past an
    unmapped 0.5 m crate at the lane's centre (10, 6)."""
    cfg = _config(config, inflation_radius_m, seed, 90.0)
    grid = framed(orchard_grid(20.0, 12.0, seed=seed, jitter_m=0.0))
    world = MapWorld(grid, cfg.costmap.occupied_threshold, seed=seed)
    world.add_static(_box(world, (10.0, 6.0), (0.25, 0.25)))
    mission = Mission([Waypoint(17.5, 6.0, 0.0)], Waypoint(2.5, 6.0, 0.0))
    return _drive(grid, world, mission, cfg)


def temporary_obstacle_trial(seed: int = 0, config: NavigationConfig | None = None) -> dict:
    """A 0.6 m round obstacle appears on the path 3 m ahead of the robot 3 s into the run, and goes again
    after 25 s."""
    cfg = _config(config, None, seed, 90.0)
    grid = framed(corridor())
    world = MapWorld(grid, cfg.costmap.occupied_threshold, seed=seed)
    state = {"id": None, "done": False}

    def events(t_s: float) -> None:
        if t_s >= 3.0 and state["id"] is None and not state["done"]:
            state["id"] = world.add_circle((7.0, 2.5), 0.3)
        if t_s >= 25.0 and state["id"] is not None:
            world.remove(state["id"])
            state["id"], state["done"] = None, True

    mission = Mission([Waypoint(12.0, 2.5, 0.0)], Waypoint(2.0, 2.5, 0.0))
    return _drive(grid, world, mission, cfg, events)
