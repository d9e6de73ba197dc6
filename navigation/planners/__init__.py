"""Global planners behind one interface, chosen by name (`GlobalPlanner(config).plan(costmap, start, goal)`).

Names: `dijkstra`, `astar` (8-connected, Euclidean g and h), `improved-astar-printed` and
`improved-astar-text` (the two literal readings of the paper's adaptive weight, see heuristics.py),
and `improved-astar`, the default: the printed reading floored at A*'s weight of 1, as measured by
benchmarks/planners.py. On 60 plans across 1540 x 480-cell orchard maps (simulator ground truth and
synthetic tree rows) it expands 0.33x A*'s nodes (geometric mean; the printed reading 0.88x, the
text's 2.26x), path cost 0.9 % above the optimum on average; 0.30-0.73x on the mazes, the open map
and the simulator's orchard, where the printed reading took 0.61-10.7x.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from navigation.config import PlannerConfig
from navigation.costmap import INSCRIBED, MAX_INFLATED, UNKNOWN, Costmap
from navigation.errors import NoPathFound, UnknownPlanner
from navigation.planners import path_metrics
from navigation.planners.endpoints import endpoint_cell
from navigation.planners.grid_search import grid_search
from navigation.planners.heuristics import weighted_heuristic
from navigation.planners.postprocess import densify, segment_table, shortcut, smooth

DEFAULT_READING = "improved-astar-floored"
SEARCH_KIND = {"dijkstra": "dijkstra", "astar": "astar", "improved-astar": DEFAULT_READING,
               "improved-astar-printed": "improved-astar-printed", "improved-astar-text": "improved-astar-text"}


@dataclass(frozen=True)
class Plan:
    """path_xy : (N, 2) metres in the costmap's frame.  yaw_rad : (N,).  cells : (K, 2) the raw grid path.
    cost_m : what the search minimised along `cells`: step lengths (m) times the step-cost factor."""

    planner: str
    path_xy: np.ndarray
    yaw_rad: np.ndarray
    cells: np.ndarray
    nodes_expanded: int
    length_m: float
    raw_length_m: float
    cost_m: float
    time_s: float
    min_clearance_m: float
    smoothness_rad: float
    start_cell: tuple[int, int]
    goal_cell: tuple[int, int]

    def summary(self) -> dict:
        return {"planner": self.planner, "nodes_expanded": self.nodes_expanded, "length_m": self.length_m,
                "raw_length_m": self.raw_length_m, "cost_m": self.cost_m, "time_s": self.time_s, "min_clearance_m": self.min_clearance_m,
                "smoothness_rad": self.smoothness_rad, "n_poses": int(self.path_xy.shape[0])}


def traversable(costmap: Costmap, allow_unknown: bool, clearance_margin_m: float = 0.0) -> np.ndarray:
    """(H, W) bool: cells the robot's centre may occupy: below inscribed (unknown when allowed) and
    farther than inscribed radius + margin from any obstacle cell centre."""
    ok = costmap.cost < INSCRIBED
    if allow_unknown:
        ok |= costmap.cost == UNKNOWN
    if clearance_margin_m > 0:
        ok &= costmap.distance_m > costmap.inscribed_radius_m + clearance_margin_m + 1e-6
    return ok


class GlobalPlanner:
    def __init__(self, config: PlannerConfig | None = None, name: str | None = None):
        self.config = config or PlannerConfig()
        self.name = name or self.config.name
        if self.name not in SEARCH_KIND:
            raise UnknownPlanner(f"unknown planner '{self.name}' (known: {', '.join(SEARCH_KIND)})")

    def plan(self, costmap: Costmap, start_xy, goal_xy, goal_yaw_rad: float | None = None,
             exact_ends: bool = False) -> Plan:
        """Plan from start (x, y) to goal (x, y) metres; with `exact_ends` the path runs from the start
        to the goal asked (`_exact_ends`), else between their cells' centres, what the closed loop's
        replans follow. Raises StartOutsideMap, GoalOutsideMap, StartOccupied, GoalOccupied or NoPathFound."""
        cfg = self.config
        t0 = time.perf_counter()
        passable = traversable(costmap, cfg.allow_unknown, cfg.clearance_margin_m)
        start = endpoint_cell(costmap, passable, start_xy, "start", cfg.snap_tolerance_m)
        goal = endpoint_cell(costmap, passable, goal_xy, "goal", cfg.snap_tolerance_m)
        kind = SEARCH_KIND[self.name]
        factor = None
        if cfg.cost_penalty > 0:
            levels = np.arange(256, dtype=np.float64)  # one factor per cost value, looked up per cell
            inflated = np.where(levels <= MAX_INFLATED, levels, 0.0)
            factor = (1.0 + cfg.cost_penalty * inflated / MAX_INFLATED)[costmap.cost]
        result = grid_search(passable, start, goal, weighted_heuristic(passable.shape, start, goal, kind), factor)
        if result.cells is None:
            raise NoPathFound(
                f"no path from start ({start_xy[0]:.2f}, {start_xy[1]:.2f}) to goal ({goal_xy[0]:.2f}, "
                f"{goal_xy[1]:.2f}): they are not connected through traversable cells "
                f"({result.nodes_expanded} cells reachable)")
        raw = costmap.grid_to_world(result.cells)
        path = _exact_ends(costmap, passable, raw, start_xy, goal_xy, start, goal) if exact_ends else raw
        if path.shape[0] > 2 and (cfg.shortcut or cfg.smooth):
            table = segment_table(costmap, passable)
            if cfg.shortcut:
                path = shortcut(costmap, table, path)
            if cfg.smooth:
                path = smooth(costmap, table, densify(path, 2 * costmap.resolution_m), cfg.smooth_iterations)
        elapsed = time.perf_counter() - t0
        return Plan(
            planner=self.name, path_xy=path, yaw_rad=path_metrics.headings_rad(path, goal_yaw_rad),
            cells=result.cells, nodes_expanded=result.nodes_expanded, length_m=path_metrics.length_m(path),
            raw_length_m=path_metrics.length_m(raw), cost_m=result.cost_cells * costmap.resolution_m, time_s=elapsed,
            min_clearance_m=path_metrics.min_clearance_m(costmap, path),
            smoothness_rad=path_metrics.smoothness_rad(path),
            start_cell=(int(start[0]), int(start[1])), goal_cell=(int(goal[0]), int(goal[1])))


def _exact_ends(costmap: Costmap, passable: np.ndarray, xy: np.ndarray, start_xy, goal_xy, start_rc, goal_rc) -> np.ndarray:
    """The searched cells' centres xy (N, 2) with the first and last replaced by the start and goal
    asked, where each lies in its own (unsnapped) cell and the segment to the next point crosses
    traversable cells only; the search is unchanged, the ends no longer sit on cell centres."""
    start_xy, goal_xy = np.asarray(start_xy, np.float64)[:2], np.asarray(goal_xy, np.float64)[:2]
    out = xy[[0, 0]] if xy.shape[0] == 1 else xy.copy()  # one cell: start and goal both in it
    for end, asked, cell, neighbour in ((0, start_xy, start_rc, 1), (-1, goal_xy, goal_rc, -2)):
        if tuple(costmap.world_to_grid(asked)) != tuple(cell):
            continue  # snapped to another cell: the asked point is not traversable
        step = out[neighbour] - asked
        t = np.linspace(0.0, 1.0, int(np.hypot(*step) / (0.25 * costmap.resolution_m)) + 3)[:, None]
        rc = costmap.world_to_grid(asked + t * step)
        if passable[rc[:, 0], rc[:, 1]].all():
            out[end] = asked
    return out


def plan_path(costmap: Costmap, start_xy, goal_xy, config: PlannerConfig | None = None,
              name: str | None = None, goal_yaw_rad: float | None = None) -> Plan:
    """One-call form of `GlobalPlanner(config, name).plan(...)`."""
    return GlobalPlanner(config, name).plan(costmap, start_xy, goal_xy, goal_yaw_rad)
