"""The `orchard-plan` job: costmap, plan, and its files (path.csv, plan.png)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.records import OccupancyGrid
from navigation.config import NavigationConfig
from navigation.costmaps import costmap_from_grid
from navigation.picture import draw_plan
from navigation.planners import GlobalPlanner


def write_path_csv(path: Path, xy: np.ndarray, yaw: np.ndarray) -> None:
    rows = np.column_stack([xy, yaw])
    np.savetxt(path, rows, delimiter=",", header="x,y,yaw", comments="", fmt="%.6f")


def run_plan(grid: OccupancyGrid, start_xy, goal_xy, goal_yaw_rad, config: NavigationConfig, out_dir: Path) -> dict:
    costmap = costmap_from_grid(grid, config.costmap, config.footprint)
    plan = GlobalPlanner(config.planner).plan(costmap, start_xy, goal_xy, goal_yaw_rad)
    write_path_csv(out_dir / "path.csv", plan.path_xy, plan.yaw_rad)
    draw_plan(out_dir / "plan.png", costmap, {plan.planner: plan.path_xy})
    return plan.summary()
