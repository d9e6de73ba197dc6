"""The `orchard-navigate --sim` job: the simulator's closed loop (a scenario's world), or its
skid-steer plant with a laser on the map as the world; the files (driven.csv, navigation.png, speed.png)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.records import OccupancyGrid
from navigation.closed_loop import run_mission
from navigation.config import NavigationConfig
from navigation.map_world import MapWorld
from navigation.mission import Mission


def simulated_plant(grid: OccupancyGrid, start_xy, start_yaw_rad: float, seed: int = 0):
    from datasets.sim.config import GroundConfig, RobotConfig
    from datasets.sim.robot import SkidSteerPlant
    from datasets.sim.terrain import Ground

    h, w = grid.shape
    x0, y0 = grid.origin_xy
    bounds = (x0, y0, x0 + w * grid.resolution_m, y0 + h * grid.resolution_m)
    ground = Ground(GroundConfig(), bounds, np.random.default_rng(seed))
    return SkidSteerPlant(RobotConfig(), ground, start_xy, start_yaw_rad, seed=seed)


def run_navigation(grid: OccupancyGrid, mission: Mission, config: NavigationConfig, out_dir: Path | None,
                   world: MapWorld | None = None, events=None, scenario: str | None = None) -> dict:
    """Drive the mission. The world: the simulator's scenario `scenario` when given (its plant, scans
    and obstacles; `grid` is then only the map planned on), else `world`, else the map itself."""
    start = mission.start or mission.waypoints[0]
    waypoints = mission.waypoints if mission.start else mission.waypoints[1:] or mission.waypoints
    if scenario is not None:
        from navigation.sim_world import scenario_world

        world = scenario_world(scenario, (start.x, start.y), start.yaw or 0.0, config.localisation.seed)
        plant = world.plant
    else:
        world = world or MapWorld(grid, config.costmap.occupied_threshold)
        plant = simulated_plant(grid, (start.x, start.y), start.yaw or 0.0, config.localisation.seed)
    summary, log = run_mission(grid, waypoints, plant, world.scan, config, truth_distance=world.truth_distance,
                               events=events)
    if out_dir is not None:
        write_files(Path(out_dir), grid, log)
    return summary


def write_files(out_dir: Path, grid: OccupancyGrid, log) -> None:
    from datasets.pictures import draw_top_view, plot_series

    a = log.arrays()
    if a["t_s"].size == 0:
        return
    rows = np.column_stack([a["t_s"], a["true_pose"], a["est_pose"], a["command"], a["velocity"]])
    np.savetxt(out_dir / "driven.csv", rows, delimiter=",", fmt="%.5f", comments="",
               header="t_s,x,y,yaw,est_x,est_y,est_yaw,cmd_v,cmd_omega,v,omega")
    trajectories = {f"plan {i}": p for i, p in enumerate(log.plans[:3])}
    trajectories["driven"] = a["true_pose"][:, :2]
    draw_top_view(out_dir / "navigation.png", trajectories, grid=grid)
    plot_series(out_dir / "speed.png", {"speed": (a["t_s"], a["velocity"][:, 0]),
                                         "command": (a["t_s"], a["command"][:, 0])}, "time (s)", "speed (m/s)")
