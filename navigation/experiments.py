"""The paper's navigation experiments as procedures on simulated worlds (benchmarks and tests run them).

- obstacle avoidance against the inflation radius: a 4 m corridor with a 1 m box on the route that
  the map does not show (the scans find it), 1.5 m to pass on either side; with `gap_m` the box
  grows sideways until only that much room is left on each side;
- an orchard block (rows 4 m apart, trunks 0.25 m in radius): an unmapped 0.5 m crate in the middle
  of a lane, 1.5 m to the trunks on either side, as in the corridor;
- waypoint stops: a loop of waypoints through orchard rows, a dwell at each;
- a temporary obstacle (0.6 m, round) dropped on the global path while the robot drives.

The obstacle trials return the closed-loop summary plus the footprint clearance along the whole
drive: `clearance_min_m`, `clearance_p5_m` and where the minimum happened (`clearance_min_xy`), rounded
to the world's 5 cm cells, and `exact_clearance_min_m`, `exact_clearance_p5_m` from the footprint
polygon to the cells' squares.
`map_world_localisation` is the localisation these worlds call for.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from datasets.records import OccupancyGrid
from navigation.config import LocalisationConfig, NavigationConfig
from navigation.drive_clearance import ClearanceTrack
from navigation.map_world import MapWorld
from navigation.mission import Mission, Waypoint
from navigation.navigate_job import run_navigation
from navigation.synthetic_maps import orchard_grid


def map_world_localisation(method: str = "amcl") -> LocalisationConfig:
    """The localisation for these worlds: their obstacles are map cells that a planar laser sees at
    their surfaces, so AMCL scores the scans against the surfaces (surface_upsample=2). On the map as
    built the likelihood field is flat inside the corridor's 0.5 m walls and the estimate leans
    towards the nearer wall: 2.8 cm sideways beside the box (0.3 cm with the surfaces)."""
    return LocalisationConfig(method=method, surface_upsample=2)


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
