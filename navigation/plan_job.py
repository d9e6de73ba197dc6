"""The `orchard-plan` job: costmap, plan, and its files (path.csv, plan.png)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from datasets.atomic_write import written_atomically
from datasets.records import OccupancyGrid
from navigation.config import NavigationConfig
from navigation.costmap import LETHAL, UNKNOWN
from navigation.costmaps import costmap_from_grid
from navigation.picture import draw_plan
from navigation.planners import GlobalPlanner


def write_path_csv(path: Path, xy: np.ndarray, yaw: np.ndarray) -> None:
    rows = np.column_stack([xy, yaw])
    with written_atomically(path) as tmp:
        np.savetxt(tmp, rows, delimiter=",", header="x,y,yaw", comments="", fmt="%.6f")


def run_plan(grid: OccupancyGrid, start_xy, goal_xy, goal_yaw_rad, config: NavigationConfig, out_dir: Path,
             start_yaw_rad: float | None = None) -> dict:
    """One plan. With the start's yaw, a start where DWA could not turn (between two trunks, facing
    along the row) begins with the manoeuvre out of it (`WaypointController.escape_for`): its poses
    lead path.csv, the plan goes on from its end, and the summary's `escape` describes it; a start
    whose footprint overlaps an obstacle or that no manoeuvre gets out of is refused (StartTrapped)."""
    costmap = costmap_from_grid(grid, config.costmap, config.footprint)
    in_obstacle = int(costmap.cost_at(np.asarray(start_xy, dtype=np.float64))) in (LETHAL, UNKNOWN)  # the planner names those
    escape = None if start_yaw_rad is None or in_obstacle else _escape(grid, start_xy, start_yaw_rad, goal_xy, goal_yaw_rad, config)
    from_xy = start_xy if escape is None else escape.poses[-1, :2]
    plan = GlobalPlanner(config.planner).plan(costmap, from_xy, goal_xy, goal_yaw_rad, exact_ends=True)
    xy, yaw = plan.path_xy, plan.yaw_rad
    if escape is not None:
        xy, yaw = np.vstack([escape.poses[:, :2], xy]), np.concatenate([escape.poses[:, 2], yaw])
    write_path_csv(out_dir / "path.csv", xy, yaw)
    paths = {plan.planner: plan.path_xy} if escape is None else {"escape": escape.poses[:, :2], plan.planner: plan.path_xy}
    draw_plan(out_dir / "plan.png", costmap, paths)
    return plan.summary() if escape is None else {**plan.summary(), "escape": escape.summary()}


def _escape(grid: OccupancyGrid, start_xy, start_yaw_rad: float, goal_xy, goal_yaw_rad, config: NavigationConfig):
    from navigation.controller import WaypointController
    from navigation.errors import StartTrapped
    from navigation.mission import Waypoint

    controller = WaypointController(grid, config)
    controller.start(Waypoint(float(goal_xy[0]), float(goal_xy[1]), goal_yaw_rad), 0)
    try:
        return controller.escape_for(np.array([start_xy[0], start_xy[1], start_yaw_rad], dtype=np.float64))
    except StartTrapped as exc:
        raise StartTrapped(f"start {exc}") from None


def run_row_plan(grid: OccupancyGrid, start_xy, start_yaw_rad, config: NavigationConfig, out_dir: Path,
                 map_name: str) -> dict:
    """`orchard-plan --rows`: the coverage route of every lane (path.csv, plan.png with the rows,
    waypoints.yaml for `orchard-navigate --waypoints`)."""
    import yaml

    from datasets.cli_common import write_text_whole
    from navigation.row_coverage import plan_row_coverage

    costmap = costmap_from_grid(grid, config.costmap, config.footprint)
    route, model = plan_row_coverage(grid, costmap, start_xy, config, map_name=map_name)
    write_path_csv(out_dir / "path.csv", route.path_xy, route.yaw_rad)
    rows_xy = [np.vstack([r.start_xy, r.end_xy]) for r in model.rows]
    draw_plan(out_dir / "plan.png", costmap, {"row coverage": route.path_xy}, lines_xy=rows_xy)
    start = {"x": float(start_xy[0]), "y": float(start_xy[1]),
             "yaw": float(route.lanes[0].yaw_rad if start_yaw_rad is None else start_yaw_rad)}
    write_text_whole(out_dir / "waypoints.yaml", yaml.safe_dump({"start": start, "waypoints": route.waypoints()},
                                                                sort_keys=False, default_flow_style=None))
    summary = {"planner": config.planner.name, "rows": len(model.rows), **route.summary()}
    lines = [f"left out {reason}" for reason in route.left_out]
    lines += [line for line in (_cut_lanes(route), _short_lanes(route)) if line]
    for line in lines:
        warnings.warn(line)
    if lines:
        summary["warnings"] = lines
    return summary


def _cut_short_m(lane) -> float:
    """How far the lane's driven line falls short of its measured one (ends pulled back from the rows)."""
    return float(np.linalg.norm(lane.measured.exit_xy - lane.measured.entry_xy) - np.linalg.norm(lane.exit_xy - lane.entry_xy))


def _cut_lanes(route, tolerance_m: float = 0.5) -> str | None:
    """The lanes whose ends were pulled back short of the row ends, in words (the map not known or
    not reachable from the start that far along the rows)."""
    cut = sorted((lane.index, _cut_short_m(lane)) for lane in route.lanes if _cut_short_m(lane) > tolerance_m)
    if not cut:
        return None
    lanes = ", ".join(f"lane {index} {short:.1f} m" for index, short in cut)
    return (f"the route stops short of the row ends ({lanes}): the map beyond is unknown or not reachable "
            f"from the start")


def _short_lanes(route, full: float = 0.95) -> str | None:
    """The lanes the route leaves partly uncovered, in words (a footprint wider than the lane, a block)."""
    low = [(lane.index, share) for lane, share in zip(route.lanes, route.coverage)
           if share < full and _cut_short_m(lane) <= 0.5]
    if not low:
        return None
    lanes = ", ".join(f"lane {index} {100 * share:.0f} %" for index, share in sorted(low))
    return (f"the route leaves lanes uncovered ({lanes} of the centre line within {route.coverage_radius_m:.1f} m): "
            f"the robot does not fit between those rows, or something blocks them")
