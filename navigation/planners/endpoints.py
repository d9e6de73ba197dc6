"""Start and goal checks: outside the map, in an obstacle, or snapped to the nearest free cell."""

from __future__ import annotations

import numpy as np

from navigation.costmap import INSCRIBED, LETHAL, UNKNOWN, Costmap
from navigation.errors import GoalOccupied, GoalOutsideMap, StartOccupied, StartOutsideMap

_COST_NAMES = {LETHAL: "lethal obstacle", INSCRIBED: "inscribed inflation", UNKNOWN: "unknown space"}


def _bounds(costmap: Costmap) -> str:
    h, w = costmap.shape
    x0, y0 = costmap.origin_xy
    r = costmap.resolution_m
    return f"x {x0:.2f}..{x0 + w * r:.2f} m, y {y0:.2f}..{y0 + h * r:.2f} m"


def endpoint_cell(costmap: Costmap, passable: np.ndarray, xy, role: str, snap_tolerance_m: float) -> np.ndarray:
    """The (row, col) to plan from/to for `role` "start" or "goal", snapped within the tolerance when the
    cell itself is not passable. Raises the error of the failure mode."""
    outside, occupied = (StartOutsideMap, StartOccupied) if role == "start" else (GoalOutsideMap, GoalOccupied)
    xy = np.asarray(xy, dtype=np.float64)[:2]
    rc = costmap.world_to_grid(xy)
    where = "(" + ", ".join(f"{v:.2f}" if abs(v) < 1e9 else f"{v:.3g}" for v in xy) + ")"
    if not costmap.inside(rc):
        raise outside(f"{role} {where} lies outside the map ({_bounds(costmap)})")
    if passable[rc[0], rc[1]]:
        return rc
    cost = int(costmap.cost[rc[0], rc[1]])
    kind = _COST_NAMES.get(cost, "the clearance margin of an obstacle")
    if snap_tolerance_m > 0:
        reach = int(np.ceil(snap_tolerance_m / costmap.resolution_m))
        r0, c0 = max(rc[0] - reach, 0), max(rc[1] - reach, 0)
        window = passable[r0:rc[0] + reach + 1, c0:rc[1] + reach + 1]
        rows, cols = np.nonzero(window)
        if rows.size:
            dist = np.hypot(rows + r0 - rc[0], cols + c0 - rc[1]) * costmap.resolution_m
            best = int(np.argmin(dist))
            if dist[best] <= snap_tolerance_m + 1e-9:
                return np.array([rows[best] + r0, cols[best] + c0])
        raise occupied(f"{role} {where} lies in {kind} and no free cell is within {snap_tolerance_m:.2f} m")
    raise occupied(f"{role} {where} lies in {kind} (cost {cost})")
