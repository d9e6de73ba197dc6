"""The paper's navigation experiments as procedures on simulated worlds (benchmarks and tests run them).

- obstacle avoidance against the inflation radius: a 4 m corridor with a 1 m box on the route that
  the map does not show (the scans find it), 1.5 m to pass on either side; with `gap_m` the box
  grows sideways until only that much room is left on each side;
- waypoint stops: a loop of waypoints through orchard rows, a dwell at each;
- a temporary obstacle dropped on the global path while the robot drives.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from datasets.records import OccupancyGrid
from navigation.config import NavigationConfig
from navigation.map_world import MapWorld
from navigation.mission import Mission, Waypoint
from navigation.navigate_job import run_navigation
from navigation.synthetic_maps import orchard_grid


def corridor(length_m: float = 14.0, width_m: float = 4.0, resolution_m: float = 0.05) -> OccupancyGrid:
    rows, cols = int(round((width_m + 1.0) / resolution_m)), int(round(length_m / resolution_m))
    data = np.zeros((rows, cols), np.int8)
    wall = int(round(0.5 / resolution_m))
    data[:wall, :] = data[-wall:, :] = OccupancyGrid.OCCUPIED
    data[:, :2] = data[:, -2:] = OccupancyGrid.OCCUPIED
    return OccupancyGrid(data, resolution_m)


def framed(grid: OccupancyGrid, margin_m: float = 1.0) -> OccupancyGrid:
    """The map with `margin_m` of unknown cells around it (same world coordinates): its outer walls
    no longer lie on the map's edge, where a laser end point past a one-cell wall would land off the
    map and score as far from everything (a one-sided pull on AMCL of a few centimetres)."""
    pad = int(round(margin_m / grid.resolution_m))
    origin = (grid.origin_xy[0] - pad * grid.resolution_m, grid.origin_xy[1] - pad * grid.resolution_m)
    return OccupancyGrid(np.pad(grid.data, pad, constant_values=OccupancyGrid.UNKNOWN), grid.resolution_m, origin,
                         grid.frame)


def obstacle_trial(inflation_radius_m: float, gap_m: float | None = None, seed: int = 0,
                   config: NavigationConfig | None = None) -> dict:
    """Drive 10 m down the corridor past an unmapped box. Returns the closed-loop summary."""
    cfg = config or NavigationConfig()
    cfg = dataclasses.replace(
        cfg, costmap=dataclasses.replace(cfg.costmap, inflation_radius_m=inflation_radius_m),
        localisation=dataclasses.replace(cfg.localisation, seed=seed),
        mission=dataclasses.replace(cfg.mission, max_duration_s=90.0))
    grid = framed(corridor())
    world = MapWorld(grid, seed=seed)
    centre_y = 0.5 + 2.0
    half_width = 0.5 if gap_m is None else 2.0 - gap_m
    box = world.grid.grid_to_world(np.stack(np.indices(grid.shape), axis=-1))
    inside = (np.abs(box[..., 0] - 7.0) <= 0.5) & (np.abs(box[..., 1] - centre_y) <= half_width)
    world.add_static(inside)  # the world has the box; the map the robot plans on does not
    mission = Mission([Waypoint(12.0, centre_y, 0.0)], Waypoint(2.0, centre_y, 0.0))
    summary = run_navigation(grid, mission, cfg, None, world=world)
    summary["inflation_radius_m"] = inflation_radius_m
    return summary


def waypoint_trial(seed: int = 0, config: NavigationConfig | None = None, dwell_s: float = 5.0) -> dict:
    """Four waypoints through a 30 m x 20 m orchard block (rows 4 m apart), a dwell at each."""
    cfg = config or NavigationConfig()
    cfg = dataclasses.replace(cfg, localisation=dataclasses.replace(cfg.localisation, seed=seed))
    grid = framed(orchard_grid(30.0, 20.0, seed=seed))
    waypoints = [Waypoint(10.0, 6.0, 0.0, dwell_s), Waypoint(27.5, 10.0, np.pi / 2, dwell_s),
                 Waypoint(15.0, 14.0, np.pi, dwell_s), Waypoint(2.5, 6.0, -np.pi / 2, dwell_s)]
    mission = Mission(waypoints, Waypoint(2.5, 2.0, 0.0))
    return run_navigation(grid, mission, cfg, None)


def temporary_obstacle_trial(seed: int = 0, config: NavigationConfig | None = None) -> dict:
    """A 0.6 m round obstacle appears on the path 3 m ahead of the robot 3 s into the run and goes
    again after 25 s."""
    cfg = config or NavigationConfig()
    cfg = dataclasses.replace(cfg, localisation=dataclasses.replace(cfg.localisation, seed=seed),
                              mission=dataclasses.replace(cfg.mission, max_duration_s=90.0))
    grid = framed(corridor())
    world = MapWorld(grid, seed=seed)
    state = {"id": None, "done": False}

    def events(t_s: float) -> None:
        if t_s >= 3.0 and state["id"] is None and not state["done"]:
            state["id"] = world.add_circle((7.0, 2.5), 0.3)
        if t_s >= 25.0 and state["id"] is not None:
            world.remove(state["id"])
            state["id"], state["done"] = None, True

    mission = Mission([Waypoint(12.0, 2.5, 0.0)], Waypoint(2.0, 2.5, 0.0))
    return run_navigation(grid, mission, cfg, None, world=world, events=events)
