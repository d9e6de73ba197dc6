"""The paper's guide nodes: which node of the global path the local planner heads for.

The global plan was made before the local costmap saw what is near, and it keeps only the
planner's margin, so each node ahead first slides across the path to the cheapest point of the
local costmap within reach on that line (the nearest among equals): the middle of a gap whose two
sides are both inflated, the edge of the inflation beside a single obstacle, or where it is in free
space. The target is then the furthest slid node within the lookahead that the robot can run
straight to without paying more cost than the slid path does on the way (the rule the planner's
shortcuts follow); when the node at the lookahead is blocked by an obstacle the map did not show,
the next free node in the local window takes over.

The cell reads, the centre cost and the slide are compiled passes over the points (a control step
reads about 2000 of them): the same operations, in float32 where the numpy code was, as that code,
which tests/test_dwa_kernels.py keeps as their specification.
"""

from __future__ import annotations

import functools

import numpy as np

from datasets.numba_cache import njit
from navigation.costmap import INSCRIBED, UNKNOWN, Costmap

LINE_SAMPLES = 24  # points on the straight line from the robot to a candidate node
LINE_T = np.linspace(0.0, 1.0, LINE_SAMPLES)[1:]  # where along the line they lie (0: the robot)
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
    xy = np.asarray(xy, dtype=np.float64)
    flat = np.ascontiguousarray(xy.reshape(-1, 2))
    return _centre_costs(flat, *_cells(costmap, keep_clear_m)).reshape(xy.shape[:-1])


def slide_across(nodes: np.ndarray, directions: np.ndarray, costmap: Costmap, reach_m: float,
                 keep_clear_m: float) -> np.ndarray:
    """nodes (K, 2), path directions (K, 2) -> (K, 2): each node moved along the normal of its
    direction, within reach_m, to the cheapest point by `centre_cost` (rounded to 0.001) joined to it
    by cells below inscribed (no jumping over an obstacle); the nearest to the node among equal
    costs. A node in an inscribed or worse cell stays where it is. One compiled pass over the
    K x (2 reach / resolution + 1) points."""
    offsets, centre = _offsets(float(reach_m), float(costmap.resolution_m))
    normal = np.column_stack([-directions[:, 1], directions[:, 0]])
    normal /= np.maximum(np.hypot(normal[:, 0], normal[:, 1]), 1e-9)[:, None]
    return _slide(np.ascontiguousarray(nodes, dtype=np.float64), np.ascontiguousarray(normal), offsets, centre,
                  float(reach_m), *_cells(costmap, keep_clear_m))


def cells_at(costmap: Costmap, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(..., 2) metres -> (cost (...,) uint8, distance (...,) float32): `Costmap.cost_at` and
    `Costmap.distance_at` in one compiled pass (UNKNOWN and 0 outside the map)."""
    xy = np.asarray(xy, dtype=np.float64)
    cost, distance = _cell_values(np.ascontiguousarray(xy.reshape(-1, 2)), *_cells(costmap, 1.0)[:5])
    return cost.reshape(xy.shape[:-1]), distance.reshape(xy.shape[:-1])


@functools.lru_cache(maxsize=8)
def _offsets(reach_m: float, resolution_m: float) -> tuple[np.ndarray, int]:
    """The offsets (M,) a node may slide by, and the index of the zero offset."""
    offsets = np.arange(-reach_m, reach_m + 1e-9, resolution_m)
    offsets.flags.writeable = False
    return offsets, int(np.argmin(np.abs(offsets)))


def _cells(costmap: Costmap, keep_clear_m: float) -> tuple:
    """What the compiled passes read of a costmap, with `pose_cost`'s float32 constants."""
    return (costmap.cost, costmap.distance_m, float(costmap.origin_xy[0]), float(costmap.origin_xy[1]),
            float(costmap.resolution_m), np.float32(costmap.inscribed_radius_m),
            np.float32(1.0 / INSCRIBED), np.float32(1.0 / keep_clear_m))


@njit(nogil=True, inline="always")
def _cell_at(x, y, cost, distance, origin_x, origin_y, res):
    """-> (cost, distance) of the cell under (x, y), as OccupancyGrid.world_to_grid finds it."""
    col = np.floor((x - origin_x) / res)
    row = np.floor((y - origin_y) / res)
    if 0 <= row < cost.shape[0] and 0 <= col < cost.shape[1]:
        return int(cost[int(row), int(col)]), np.float32(distance[int(row), int(col)])
    return UNKNOWN, np.float32(0.0)


@njit(nogil=True)
def _cell_values(xy, cost, distance, origin_x, origin_y, res):
    cells, distances = np.empty(xy.shape[0], np.uint8), np.empty(xy.shape[0], np.float32)
    for i in range(xy.shape[0]):
        cells[i], distances[i] = _cell_at(xy[i, 0], xy[i, 1], cost, distance, origin_x, origin_y, res)
    return cells, distances


@njit(nogil=True, inline="always")
def _centre_cost_at(x, y, cost, distance, origin_x, origin_y, res, inscribed, inv_inscribed, inv_keep):
    """-> (cost cell value, `pose_cost` of the centre) at (x, y): `centre_cost` for one point, in
    float32 as the array version computes it (UNKNOWN and distance 0 outside the map)."""
    cell, d = _cell_at(x, y, cost, distance, origin_x, origin_y, res)
    inflated = np.float32(min(cell, INSCRIBED)) * inv_inscribed
    near = np.float32(1.0) - (d - inscribed) * inv_keep
    return cell, min(max(max(inflated, near), np.float32(0.0)), np.float32(1.0))


@njit(nogil=True)
def _centre_costs(xy, cost, distance, origin_x, origin_y, res, inscribed, inv_inscribed, inv_keep):
    out = np.empty(xy.shape[0], np.float32)
    for i in range(xy.shape[0]):
        out[i] = _centre_cost_at(xy[i, 0], xy[i, 1], cost, distance, origin_x, origin_y, res, inscribed,
                                 inv_inscribed, inv_keep)[1]
    return out


@njit(nogil=True)
def _slide(nodes, normal, offsets, centre, reach_m, cost, distance, origin_x, origin_y, res, inscribed,
           inv_inscribed, inv_keep):
    m = offsets.size
    out = nodes.copy()
    free = np.empty(m, np.bool_)
    value = np.empty(m)
    for k in range(nodes.shape[0]):
        for j in range(m):
            x = nodes[k, 0] + offsets[j] * normal[k, 0]
            y = nodes[k, 1] + offsets[j] * normal[k, 1]
            cell, c = _centre_cost_at(x, y, cost, distance, origin_x, origin_y, res, inscribed, inv_inscribed, inv_keep)
            free[j] = cell < INSCRIBED
            value[j] = np.rint(np.float64(c) * 1000.0) / 1000.0  # np.round(c, 3)
        if not free[centre]:
            continue
        # The run of free cells through the node: free all the way from the node out to each offset.
        best, best_key = -1, np.inf
        run = True
        for j in range(centre, m):
            run = run and free[j]
            if run:
                key = value[j] * (m + 1) + abs(offsets[j]) / reach_m
                if best < 0 or key < best_key or (key == best_key and j < best):
                    best, best_key = j, key
        run = True
        for j in range(centre, -1, -1):
            run = run and free[j]
            if run:
                key = value[j] * (m + 1) + abs(offsets[j]) / reach_m
                if key < best_key or (key == best_key and j < best):
                    best, best_key = j, key
        out[k, 0] = nodes[k, 0] + offsets[best] * normal[k, 0]
        out[k, 1] = nodes[k, 1] + offsets[best] * normal[k, 1]
    return out


def line_cost(xy: np.ndarray, nodes: np.ndarray, costmap: Costmap, keep_clear_m: float) -> np.ndarray:
    """(K,) the highest `centre_cost` on the straight line from xy (2,) to each node (K, 2)."""
    pts = xy + (nodes - xy)[:, None, :] * LINE_T[None, :, None]  # (K, S, 2)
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
    free = cells_at(costmap, ahead)[0] < INSCRIBED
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
