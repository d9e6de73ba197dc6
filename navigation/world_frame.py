"""A map in another frame than the simulator's world (`orchard-map`'s map of a simulated bag is in
the odometry frame, the robot's start at its origin) driven in that world: the map frame's pose in
the world, from the simulated run's `world.yaml` (`T_map_odom_at_start`) beside the bag the map was
built from, or given; and the simulator's robot seen from the map frame."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from navigation.errors import NavigationError
from navigation.localisation import compose, planar_pose


def run_world_file(map_yaml: Path) -> Path | None:
    """The `world.yaml` of the simulated run whose bag the `orchard-map` run beside the map read
    (summary.json's `input`: the run's `bag/` folder or its ROS 1 bag file), if there is one."""
    try:
        source = json.loads((Path(map_yaml).parent / "summary.json").read_text()).get("input")
    except (OSError, ValueError, AttributeError):
        return None
    if not isinstance(source, str) or not source:
        return None
    world = Path(source).parent / "world.yaml"
    return world if world.is_file() else None


def map_pose_in_world(world_yaml: Path) -> tuple[np.ndarray, dict]:
    """(x, y, yaw) of the odometry frame in the world (the run's start) and the run's scenario and
    seed, from a simulated run's world.yaml."""
    try:
        doc = yaml.safe_load(Path(world_yaml).read_text())
        T = np.asarray(doc["T_map_odom_at_start"], dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError("not a finite 4 x 4 matrix")
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
        raise NavigationError(f"{world_yaml}: no usable T_map_odom_at_start ({exc})") from None
    return planar_pose(T), {"scenario": doc.get("scenario"), "seed": doc.get("seed"), "settings": doc.get("settings")}


def other_world_settings(scenario: str, seed: int, settings) -> list[str]:
    """The world settings (`world.yaml`'s `settings`) that differ from the scenario's own world, as
    'name value (scenario's value)' (the loop builds the scenario's world; a run of another block
    maps other trees)."""
    from datasets.config import to_dict
    from datasets.sim import scenario_config

    if not isinstance(settings, dict):
        return []
    own = to_dict(scenario_config(scenario, seed=seed).world)
    return [f"{key} {settings[key]} ({own[key]})" for key in own if key in settings and settings[key] != own[key]]


class WorldFramedRobot:
    """The simulator's robot (`navigation.sim_world.SimRobot`) with its truth in the map's frame,
    the map frame standing at `map_in_world` (x, y, yaw) in the world: scans and odometry are the
    robot's own and need nothing."""

    def __init__(self, robot, map_in_world: np.ndarray):
        self.robot, self.map_in_world = robot, np.asarray(map_in_world, dtype=np.float64)
        c, s = np.cos(self.map_in_world[2]), np.sin(self.map_in_world[2])
        self.R_world_map = np.array([[c, -s], [s, c]])
        self.world_in_map = compose(np.array([0.0, 0.0, -self.map_in_world[2]]),
                                    np.array([-self.map_in_world[0], -self.map_in_world[1], 0.0]))

    def step(self, v_cmd: float, omega_cmd: float, dt: float) -> None:
        self.robot.step(v_cmd, omega_cmd, dt)

    def wheel_odometry(self):
        return self.robot.wheel_odometry()

    def scan(self):
        return self.robot.scan()

    def true_pose(self) -> np.ndarray:
        return compose(self.world_in_map, self.robot.true_pose())

    def true_velocity(self) -> tuple[float, float]:
        return self.robot.true_velocity()

    def truth_distance(self, points_xy: np.ndarray) -> np.ndarray:
        """(..., 2) map-frame points -> (...) metres to the world's nearest obstacle."""
        pts = np.asarray(points_xy, dtype=np.float64)
        return self.robot.truth_distance(pts @ self.R_world_map.T + self.map_in_world[:2])

    def __getattr__(self, name):  # the scenario's own (its simulator, for events)
        return getattr(self.robot, name)
