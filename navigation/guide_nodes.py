"""The paper's guide nodes: which node of the global path the local planner heads for.

The furthest node within the lookahead that the robot can run straight to without coming closer
to obstacles than the path itself does; when that node is blocked by an obstacle the map did not
show, the next free node in the local window takes over.
"""

from __future__ import annotations

import numpy as np

from navigation.costmap import INSCRIBED, Costmap


def visible(xy: np.ndarray, nodes: np.ndarray, costmap: Costmap, reach_m: float) -> np.ndarray:
    """(K,) whether the straight line from xy (2,) to each node (K, 2) keeps the robot's centre as far
    from obstacles as the path does on the way there (up to reach_m): a line that grazes a corner
    the path goes round would lead the rollouts into it. Judged on the centre line, so that the
    robot's heading now does not matter."""
    t = np.linspace(0.0, 1.0, 24)[1:]
    pts = xy + (nodes - xy)[:, None, :] * t[None, :, None]  # (K, S, 2)
    line = costmap.distance_at(pts).min(axis=1)
    path = np.minimum.accumulate(costmap.distance_at(nodes))
    return line >= np.minimum(path, reach_m) - costmap.resolution_m


def guide_target(xy: np.ndarray, path_xy: np.ndarray, progress_index: int, costmap: Costmap,
                 lookahead_m: float, reach_m: float) -> tuple[np.ndarray, int]:
    """-> (target (2,), the path index the robot has reached). Only nodes from `progress_index` on
    (and near the robot) count, so that a path passing twice near one spot is followed in order."""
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
        seen = visible(xy, ahead[: last + 1], costmap, reach_m)
        if seen.any():
            last = int(np.flatnonzero(seen)[-1])
        elif (dist >= 0.5).any():  # nothing in sight: the first node half a metre on
            last = min(last, int(np.argmax(dist >= 0.5)))
    else:
        half = 0.5 * min(costmap.shape) * costmap.resolution_m - 0.5
        inside = np.max(np.abs(ahead - xy), axis=1) < half
        later = np.flatnonzero(free & inside & (np.arange(ahead.shape[0]) > last))
        if later.size:
            last = int(later[0])
    return ahead[last], progress_index
