"""The `orchard-navigate --sim` job: the robot is the simulator's (a scenario's world), or its
skid-steer plant and wheel odometry with a laser on the map as the world; localised by the
configured localiser (AMCL by default) from the mission's start; the files (driven.csv,
navigation.png, speed.png)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.records import OccupancyGrid
from navigation.closed_loop import run_mission
from navigation.config import NavigationConfig
from navigation.errors import NavigationError
from navigation.localisation import make_localiser
from navigation.map_world import MapRobot, MapWorld
from navigation.mission import Mission


def simulated_plant(grid: OccupancyGrid, start_xy, start_yaw_rad: float, seed: int = 0):
    """The simulator's skid-steer plant on flat-ish ground over the map, with its wheel odometry."""
    from datasets.sim.closed_loop import PlantWithOdometry
    from datasets.sim.config import GroundConfig, OdometryConfig, RobotConfig
    from datasets.sim.robot import SkidSteerPlant
    from datasets.sim.terrain import Ground

    h, w = grid.shape
    x0, y0 = grid.origin_xy
    bounds = (x0, y0, x0 + w * grid.resolution_m, y0 + h * grid.resolution_m)
    ground = Ground(GroundConfig(), bounds, np.random.default_rng(seed))
    plant = SkidSteerPlant(RobotConfig(), ground, start_xy, start_yaw_rad, seed=seed)
    return PlantWithOdometry(plant, OdometryConfig(), seed)


def run_navigation(grid: OccupancyGrid, mission: Mission, config: NavigationConfig, out_dir: Path | None,
                   world: MapWorld | None = None, events=None, scenario: str | None = None,
                   map_in_world=None) -> dict:
    """Drive the mission. The world: the simulator's scenario `scenario` when given (its plant,
    sensors and obstacles; `grid` is then only the map planned and localised on, its frame at
    `map_in_world` (x, y, yaw) in that world when given: a map in the odometry frame), else
    `world`, else the map itself. The localiser starts at the mission's start."""
    start = mission.start or mission.waypoints[0]
    waypoints = mission.waypoints if mission.start else mission.waypoints[1:] or mission.waypoints
    check_waypoints(grid, waypoints, config, first_index=len(mission.waypoints) - len(waypoints))
    start_pose = np.array([start.x, start.y, start.yaw or 0.0])
    seed = config.localisation.seed
    if scenario is not None:
        robot = _scenario_robot(scenario, start_pose, seed, map_in_world, config.localisation.level_sweeps)
        check_world(grid, robot, scenario, seed, config.costmap.occupied_threshold)
    else:
        world = world or MapWorld(grid, config.costmap.occupied_threshold, seed=seed)
        robot = MapRobot(world, simulated_plant(grid, start_pose[:2], start_pose[2], seed))
    localiser = make_localiser(config.localisation, grid, start_pose, robot.true_pose)
    check_start(grid, start, config, waypoints[0])  # after AMCL's own check, which names a start in an obstacle
    summary, log = run_mission(grid, waypoints, robot, localiser, config, events=events)
    summary = {"localisation": config.localisation.method,
               "levelling": getattr(robot, "levelling", "none (a planar world)"), **summary}
    if out_dir is not None:
        write_files(Path(out_dir), grid, log)
    return summary


def _scenario_robot(scenario: str, start_pose: np.ndarray, seed: int, map_in_world=None, level_sweeps: bool = True):
    """The scenario's robot at the mission's start, seen from the map's frame where that stands at
    `map_in_world` (x, y, yaw) in the world."""
    from navigation.localisation import compose
    from navigation.sim_world import scenario_robot
    from navigation.world_frame import WorldFramedRobot

    if map_in_world is None:
        return scenario_robot(scenario, start_pose[:2], start_pose[2], seed, level_sweeps)
    start = compose(np.asarray(map_in_world, dtype=np.float64), start_pose)
    return WorldFramedRobot(scenario_robot(scenario, start[:2], start[2], seed, level_sweeps), map_in_world)


# A map of the scenario's world has its occupied cells on that world's obstacles, to within its
# cells and a SLAM map's blur; a map of another seed's trees (or frame) leaves a quarter of them off.
WORLD_OFF_M = 0.3
WORLD_OFF_SHARE = 0.1


def check_world(grid: OccupancyGrid, robot, scenario: str, seed: int, occupied_threshold: int) -> None:
    """Refuse a map whose obstacles are not the scenario's world's: AMCL on it and the robot in that
    world would drive apart (a stuck, colliding run whose localisation error is the worlds' offset)."""
    rc = np.argwhere(grid.data >= occupied_threshold)
    if len(rc) == 0:
        return
    rc = rc[np.random.default_rng(0).permutation(len(rc))[:20000]]  # a sample is enough for a share
    xy = np.asarray(grid.origin_xy) + (rc[:, ::-1] + 0.5) * grid.resolution_m
    off = float((robot.truth_distance(xy) > WORLD_OFF_M).mean())
    if off <= WORLD_OFF_SHARE:
        return
    share = f"{100 * off:.0f} % of its occupied cells lie more than {WORLD_OFF_M:.1f} m from that world's obstacles"
    aligned = getattr(robot, "map_in_world", None)
    if aligned is not None:
        x, y, yaw = aligned
        share += f" with the map's '{grid.frame}' frame at ({x:.3f}, {y:.3f}, yaw {yaw:.4f}) in the world"
    elif grid.frame != "map":  # the simulator's worlds are in "map"
        raise NavigationError(
            f"the map is in the '{grid.frame}' frame, the simulator's '{scenario}' world in 'map': {share} "
            f"(orchard-map's map of a simulated bag is in the odometry frame, the robot's start at the origin): "
            f"give that start with --map-in-world X,Y,YAW (T_map_odom_at_start in the simulated run's world.yaml)")
    raise NavigationError(f"the map is not of the simulator's '{scenario}' world (seed {seed}): {share} (a map of "
                          f"another seed? the world's seed is localisation.seed in --config)")


def check_waypoints(grid: OccupancyGrid, waypoints, config: NavigationConfig, first_index: int = 0) -> None:
    """MissionError for a waypoint no plan can end at on the map (outside it, or in an obstacle with no
    free cell within the planner's snap tolerance), before anything drives: the mission would
    otherwise end in `no_path` at that waypoint, after driving the ones before it."""
    from navigation.errors import GoalOccupied, GoalOutsideMap, MissionError
    from navigation.planners.endpoints import endpoint_cell

    costmap, passable, snap_m, _ = _planning_costmap(grid, config)
    for k, waypoint in enumerate(waypoints, start=first_index):
        try:
            endpoint_cell(costmap, passable, (waypoint.x, waypoint.y), "goal", snap_m)
        except (GoalOccupied, GoalOutsideMap) as exc:
            raise MissionError(f"waypoint {k}: {str(exc).replace('goal ', '', 1)}") from None


def check_start(grid: OccupancyGrid, start, config: NavigationConfig, waypoint=None) -> None:
    """MissionError for a start no plan can leave (in an obstacle, or in unknown space or inflation
    with no free cell within the snap tolerance), before anything drives: the mission would otherwise
    end in `no_path` where it stands, exit 0 (AMCL accepts a start in unknown space; the
    ground-truth localiser checks nothing). A start where DWA could not turn towards `waypoint`
    (the first) needs a manoeuvre out (`WaypointController.escape_for`): the footprint overlapping
    an obstacle there, or no manoeuvre found, is refused too."""
    from navigation.costmap import LETHAL, UNKNOWN
    from navigation.errors import MissionError, StartOccupied, StartOutsideMap, StartTrapped
    from navigation.planners.endpoints import endpoint_cell

    costmap, passable, snap_m, controller = _planning_costmap(grid, config)
    rc = costmap.world_to_grid(np.array([start.x, start.y]))
    in_obstacle = costmap.inside(rc) and costmap.cost[rc[0], rc[1]] == LETHAL  # no snapping out of a trunk
    try:
        if not costmap.inside(rc) or costmap.cost[rc[0], rc[1]] in (LETHAL, UNKNOWN):
            endpoint_cell(costmap, passable, (start.x, start.y), "start", 0.0 if in_obstacle else snap_m)
        if waypoint is not None:
            controller.start(waypoint, 0)
            if controller.escape_for(np.array([start.x, start.y, start.yaw or 0.0])) is not None:
                return  # the manoeuvre ends where the planner may start
        endpoint_cell(costmap, passable, (start.x, start.y), "start", snap_m)
    except StartTrapped as exc:
        raise MissionError(f"the mission's start {exc}") from None
    except (StartOccupied, StartOutsideMap) as exc:
        raise MissionError(f"the mission's {exc}") from None


def _planning_costmap(grid: OccupancyGrid, config: NavigationConfig):
    """The global costmap, its passable cells, the snap tolerance (m) the mission plans with and the
    controller they are of."""
    from navigation.controller import WaypointController
    from navigation.planners import traversable

    controller = WaypointController(grid, config)
    costmap, planner = controller.layered.global_costmap(), controller.planner.config
    return (costmap, traversable(costmap, planner.allow_unknown, planner.clearance_margin_m), planner.snap_tolerance_m,
            controller)


def write_files(out_dir: Path, grid: OccupancyGrid, log) -> None:
    from datasets.atomic_write import written_atomically
    from datasets.pictures import draw_top_view, plot_series

    a = log.arrays()
    if a["t_s"].size == 0:
        return
    rows = np.column_stack([a["t_s"], a["true_pose"], a["est_pose"], a["command"], a["velocity"]])
    with written_atomically(out_dir / "driven.csv") as tmp:
        np.savetxt(tmp, rows, delimiter=",", fmt="%.5f", comments="",
                   header="t_s,x,y,yaw,est_x,est_y,est_yaw,cmd_v,cmd_omega,v,omega")
    trajectories = {f"plan {i}": p for i, p in enumerate(log.plans[:3])}
    trajectories["driven"] = a["true_pose"][:, :2]
    trajectories["estimated"] = a["est_pose"][:, :2]
    draw_top_view(out_dir / "navigation.png", trajectories, grid=grid)
    plot_series(out_dir / "speed.png", {"speed": (a["t_s"], a["velocity"][:, 0]),
                                         "command": (a["t_s"], a["command"][:, 0])}, "time (s)", "speed (m/s)")
