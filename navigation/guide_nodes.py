"""The paper's guide nodes: which node of the global path the local planner heads for.

The global plan was made before the local costmap saw what is near, and it keeps only the
planner's margin, so each node ahead first slides across the path to the cheapest point of the
local costmap within reach on that line (the nearest among equals): the middle of a gap whose two
sides are both inflated, the edge of the inflation beside a single obstacle, or where it is in free
space. The target is then the furthest slid node within the lookahead that the robot can run
straight to without paying more cost than the slid path does on the way (the rule the planner's
shortcuts follow); when the node at the lookahead is blocked by an obstacle the map did not show,
the next free node in the local window takes over.
"""

from __future__ import annotations

import numpy as np

from navigation.costmap import INSCRIBED, Costmap

LINE_SAMPLES = 24  # points on the straight line from the robot to a candidate node
COST_TOLERANCE = 0.12  # of the [0, 1] pose cost: a line may exceed the path's cost by this much


def pose_cost(cost: np.ndarray, clearance_m: np.ndarray, keep_clear_m: float) -> np.ndarray:
    """The local planner's cost of a pose, in [0, 1], from the inflated cost under its centre (uint8,
    inscribed and above count 1) and its footprint clearance (m): cost / 253, or the near-collision
    cost 1 - clearance / keep_clear_m where that is higher (the floor that holds whatever the
    inflation radius)."""
    inflated = np.minimum(cost, INSCRIBED).astype(np.float32) * np.float32(1.0 / INSCRIBED)
    near = 1.0 - np.asarray(clearance_m, dtype=np.float32) * np.float32(1.0 / keep_clear_m)
    return np.maximum(inflated, near).clip(0.0, 1.0)


def centre_cost(costmap: Costmap, xy: np.ndarray, keep_clear_m: float) -> np.ndarray:
    """(..., 2) -> (...,) `pose_cost` of the robot's centre at xy, its clearance taken as the
    distance to the nearest obstacle less the inscribed radius (the sides of the footprint)."""
    return pose_cost(costmap.cost_at(xy), costmap.distance_at(xy) - costmap.inscribed_radius_m, keep_clear_m)


def slide_across(nodes: np.ndarray, directions: np.ndarray, costmap: Costmap, reach_m: float,
                 keep_clear_m: float) -> np.ndarray:
    """nodes (K, 2), path directions (K, 2) -> (K, 2): each node moved along the normal of its
    direction, within reach_m, to the cheapest point by `centre_cost` joined to it by cells below
    inscribed (no jumping over an obstacle); the nearest to the node among equal costs. A node in an
    inscribed or worse cell stays where it is."""
    offsets = np.arange(-reach_m, reach_m + 1e-9, costmap.resolution_m)
    centre = int(np.argmin(np.abs(offsets)))
    normal = np.column_stack([-directions[:, 1], directions[:, 0]])
    normal /= np.maximum(np.hypot(normal[:, 0], normal[:, 1]), 1e-9)[:, None]
    pts = nodes[:, None, :] + offsets[None, :, None] * normal[:, None, :]  # (K, M, 2)
    free = costmap.cost_at(pts) < INSCRIBED
    # The run of free cells through the node: free all the way from the node out to each offset.
    run = np.zeros_like(free)
    run[:, centre:] = np.logical_and.accumulate(free[:, centre:], axis=1)
    run[:, :centre + 1] = np.logical_and.accumulate(free[:, centre::-1], axis=1)[:, ::-1]
    value = np.round(centre_cost(costmap, pts, keep_clear_m).astype(np.float64), 3)
    key = np.where(run, value, np.inf) * (offsets.size + 1) + np.abs(offsets) / reach_m
    best = np.argmin(key, axis=1)
    moved = pts[np.arange(nodes.shape[0]), best]
    return np.where(run[:, centre][:, None], moved, nodes)


def line_cost(xy: np.ndarray, nodes: np.ndarray, costmap: Costmap, keep_clear_m: float) -> np.ndarray:
    """(K,) the highest `centre_cost` on the straight line from xy (2,) to each node (K, 2)."""
    t = np.linspace(0.0, 1.0, LINE_SAMPLES)[1:]
    pts = xy + (nodes - xy)[:, None, :] * t[None, :, None]  # (K, S, 2)
    return centre_cost(costmap, pts, keep_clear_m).max(axis=1)


def guide_target(xy: np.ndarray, path_xy: np.ndarray, progress_index: int, costmap: Costmap,
                 lookahead_m: float, keep_clear_m: float, slide_m: float) -> tuple[np.ndarray, int]:
    """-> (target (2,), the path index the robot has reached). Only nodes from `progress_index` on
    (and near the robot) count, so that a path passing twice near one spot is followed in order.
    The path's last node (the goal) never slides; slide_m = 0 keeps every node on the path."""
    ahead = path_xy[progress_index:]
    dist = np.hypot(*(ahead - xy).T)
    far = np.flatnonzero(dist > lookahead_m + 1.0)
    search = dist[: max(int(far[0]), 1)] if far.size else dist
    nearest = int(np.argmin(search))
    progress_index += nearest
    ahead, dist = ahead[nearest:], dist[nearest:]
    beyond = np.flatnonzero(dist > lookahead_m)
    last = max(int(beyond[0]) - 1 if beyond.size else ahead.shape[0] - 1, 0)
    if dist[last] < 0.5 * lookahead_m and last + 1 < ahead.shape[0]:  # a sparse path: the next node
        last += 1
    free = costmap.cost_at(ahead) < INSCRIBED
    if free[last]:
        nodes = ahead[: last + 1]
        if slide_m > 0 and nodes.shape[0] > 1:
            index = np.arange(nodes.shape[0])
            directions = ahead[np.minimum(index + 1, ahead.shape[0] - 1)] - ahead[np.maximum(index - 1, 0)]
            slid = slide_across(nodes, directions, costmap, slide_m, keep_clear_m)
            if last == ahead.shape[0] - 1:
                slid[-1] = nodes[-1]
            nodes = slid
        ceiling = np.maximum.accumulate(np.maximum(centre_cost(costmap, nodes, keep_clear_m),
                                                   centre_cost(costmap, xy, keep_clear_m)))
        seen = np.flatnonzero(line_cost(xy, nodes, costmap, keep_clear_m) <= ceiling + COST_TOLERANCE)
        if seen.size:
            return nodes[seen[-1]], progress_index
        if (dist >= 0.5).any():  # nothing in sight: the first node half a metre on
            return nodes[min(last, int(np.argmax(dist >= 0.5)))], progress_index
        return nodes[last], progress_index
    half = 0.5 * min(costmap.shape) * costmap.resolution_m - 0.5
    inside = np.max(np.abs(ahead - xy), axis=1) < half
    later = np.flatnonzero(free & inside & (np.arange(ahead.shape[0]) > last))
    if later.size:
        last = int(later[0])
    return ahead[last], progress_index
