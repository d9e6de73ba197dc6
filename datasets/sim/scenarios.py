"""Named scenarios: settings (`scenario_config`) and what the robot drives in each (`plan`).

- orchard-rows: coverage of a 4-row block, 30 m rows, lawnmower over the 3 alleys with headland
  turns: about 175 s and 121 m at up to 0.8 m/s (0.4 m/s in the turns).
- waypoints: the paper's stop test: 4 waypoints along two alleys, 5 s stop at each (about 135 s).
- calibration: excitation on a 0.8 m hill: stand still, spin both ways on the slope, three
  figure-eights across it (about 145 s).
- obstacles: a 3-row block with static and temporary obstacles in the alleys, for avoidance; the
  offline run drives past them along the headland (about 37 s).
Every scenario stands still for its first 2 s (odometry pipelines initialise gravity and biases).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from datasets.config import from_dict, read_settings
from datasets.errors import ConfigError
from datasets.sim import paths
from datasets.sim.config import SCENARIOS, SimConfig
from datasets.sim.world import World

if TYPE_CHECKING:
    from datasets.sim.trajectories import Controller

START_STILL_S = 2.0  # standing still first: odometry pipelines initialise gravity and biases

_SCENARIO_SETTINGS = {
    "orchard-rows": {"world": {"rows": 4, "row_length_m": 30.0}},
    "waypoints": {"world": {"rows": 4, "row_length_m": 30.0}, "trajectory": {"kind": "waypoints", "stop_s": 5.0}},
    "calibration": {
        "world": {"rows": 3, "row_length_m": 15.0, "ground": {"hill_height_m": 0.8, "hill_radius_m": 3.0, "hill_xy": [7.5, -5.0]}},
        "trajectory": {"kind": "excitation", "cruise_speed_mps": 0.6, "excitation_loops": 3},
    },
    "obstacles": {
        "world": {"rows": 3, "row_length_m": 20.0, "obstacles": [
            {"kind": "box", "xy": [8.0, 2.0], "size": [0.6, 0.6, 0.8]},
            {"kind": "person", "xy": [14.0, 1.8], "size": [0.25, 0.25, 1.75]},
            {"kind": "cylinder", "xy": [10.0, 6.2], "size": [0.3, 0.3, 1.0], "temporary": True},
        ]},
    },
}


def merge_settings(base: dict, extra: dict) -> dict:
    """`base` with `extra` laid over it, nested mappings merged key by key."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = merge_settings(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def scenario_config(name: str | None = None, config_path=None, duration_s: float | None = None,
                    seed: int | None = None, bag_format: str | None = None) -> SimConfig:
    """The settings of scenario `name` (else the YAML file's `scenario`, else orchard-rows), overridden
    by the YAML file `config_path`, then by the arguments given (None: the file's value or the default)."""
    file_settings = read_settings(config_path) if config_path is not None else {}
    name = name or file_settings.get("scenario", "orchard-rows")
    if name not in SCENARIOS:
        raise ConfigError(f"unknown scenario '{name}' (known: {', '.join(SCENARIOS)})")
    settings = merge_settings(merge_settings({"scenario": name}, _SCENARIO_SETTINGS[name]), file_settings)
    settings["scenario"] = name
    given = {"seed": seed, "bag_format": bag_format, "duration_s": None if duration_s is None else float(duration_s)}
    settings.update({key: value for key, value in given.items() if value is not None})
    return from_dict(SimConfig, settings)


def plan(cfg: SimConfig, world: World) -> tuple[tuple[float, float], float, Controller]:
    """Start (x, y), start yaw and the controller that drives the scenario."""
    from datasets.sim.trajectories import PathFollower, Sequence, Spin, Wait  # scipy: only once driving

    t = cfg.trajectory
    r = cfg.robot
    if t.kind == "excitation":
        hill = np.array(cfg.world.ground.hill_xy)
        start = hill + [-1.5, 0.0]
        figure = paths.lemniscate(hill, 4.0, t.excitation_loops, t)
        steps = [Wait(START_STILL_S), Spin(2 * np.pi, 0.8), Spin(-2 * np.pi, 1.0),
                 PathFollower(paths.through_points([start, figure.xy[0]], t, False), t.lookahead_m, 0.0, r.max_yaw_rate_radps),
                 PathFollower(figure, t.lookahead_m, 0.0, r.max_yaw_rate_radps, accel_mps2=1.0, decel_mps2=1.2)]
        return (float(start[0]), float(start[1])), 0.0, Sequence(steps)
    if t.kind == "waypoints" and t.waypoints_xy:
        start = t.start_xy or tuple(t.waypoints_xy[0])
        path = paths.through_points([start] + [tuple(p) for p in t.waypoints_xy], t)
    elif t.kind == "waypoints":
        path = paths.lawnmower(world.rows_y, world.row_x_range, t, alleys=2)
        x0, x1 = world.row_x_range
        y0, y1 = path.xy[0, 1], path.xy[-1, 1]
        stops = [(x0 + (x1 - x0) / 3, y0), (x0 + 2 * (x1 - x0) / 3, y0), (x0 + 2 * (x1 - x0) / 3, y1), (x0 + (x1 - x0) / 3, y1)]
        path = paths.with_stops_near(path, stops)
    elif cfg.scenario == "obstacles":
        fx0, fy0, fx1, _ = world.fence_bounds_xy
        y = float(world.rows_y[0]) - cfg.world.headland_m / 2
        x0, x1 = world.row_x_range
        path = paths.through_points([(x0 - 3.0, y), (x1 + 3.0, y)], t, False)
    else:
        path = paths.lawnmower(world.rows_y, world.row_x_range, t)
    start = t.start_xy or tuple(path.xy[0])
    heading = path.xy[min(5, len(path.xy) - 1)] - path.xy[0]
    yaw = float(np.arctan2(heading[1], heading[0])) if t.start_xy is None else t.start_yaw_rad
    follower = PathFollower(path, t.lookahead_m, t.stop_s, r.max_yaw_rate_radps)
    return (float(start[0]), float(start[1])), yaw, Sequence([Wait(START_STILL_S), follower])


def planned_stops(controller: Controller) -> list[list[float]]:
    """The (x, y) where the scenario's path followers halt (the waypoints of a stop test)."""
    from datasets.sim.trajectories import PathFollower, Sequence

    steps = controller.steps if isinstance(controller, Sequence) else [controller]
    return [[float(v) for v in step.path.xy[i]] for step in steps if isinstance(step, PathFollower) for i in step.path.stops]
