"""Best-first search on an 8-connected grid: Dijkstra, A* and weighted A* share one compiled loop.

The loop works on flat row-major indices (the caller's arrays, no copies); the per-cell heuristic
and step-cost factors are precomputed with numpy. Ties in f go to the node with the larger g (deeper first), the usual
tie-break that keeps A* from flooding plateaus of equal f (see TIE); equal keys then go to the
smaller flat index, so the expansion order is fully determined.

The loop is compiled with numba (a plain-Python heap loop costs about 0.5 us per node, 0.7 s for a
corner-to-corner plan across 1000 x 1000 cells). The compiled code is cached on disk
(datasets/numba_cache.py) and built at install time (navigation/planners/precompile.py, run by
`make setup`), so no plan pays the 2 s of compilation.
The open list is numba's heapq on a list of (key, node) tuples with lazy deletion: a node is pushed
again when its g improves and stale entries are skipped when popped. (A hand-written heap on two
numpy arrays measured 3x slower.)
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from datasets.numba_cache import njit

SQRT2 = math.sqrt(2.0)
# Ties in f go to the deeper node: f is keyed as g (1 - 1e-9) + w h, an order change far below
# one step of cost on any grid this size.
TIE = 1.0 - 1e-9


@dataclass(frozen=True)
class SearchResult:
    """cells : (K, 2) int (row, col) from start to goal, or None when unreachable.
    cost_cells : path cost in cell units (steps weighted by the step-cost factor)."""

    cells: np.ndarray | None
    cost_cells: float
    nodes_expanded: int


@njit
def _search(free, hw, factor, use_hw, use_factor, start, goal, width, tie):
    """free : (n,) bool flat row-major grid of `width` columns.  hw, factor : (n,) float64 (read
    only when use_*). Returns (parent (n,) int64, g (n,) float64, expanded, found)."""
    n = free.size
    height = n // width
    d_row = np.array([-1, 1, 0, 0, -1, -1, 1, 1], dtype=np.int64)
    d_col = np.array([0, 0, -1, 1, -1, 1, -1, 1], dtype=np.int64)
    lengths = np.array([1.0, 1.0, 1.0, 1.0, SQRT2, SQRT2, SQRT2, SQRT2])
    g = np.full(n, np.inf)
    parent = np.full(n, -1, dtype=np.int64)
    open_ok = free.copy()  # free and not yet expanded
    g[start] = 0.0
    heap = [(0.0, np.int64(start))]
    expanded = 0
    found = False
    while len(heap) > 0:
        u = heapq.heappop(heap)[1]
        if not open_ok[u]:
            continue
        open_ok[u] = False
        expanded += 1
        if u == goal:
            found = True
            break
        gu = g[u]
        row, col = u // width, u % width
        for k in range(8):
            r, c = row + d_row[k], col + d_col[k]
            if r < 0 or r >= height or c < 0 or c >= width:
                continue
            v = r * width + c
            if open_ok[v]:
                gv = gu + lengths[k] * factor[v] if use_factor else gu + lengths[k]
                if gv < g[v]:
                    g[v] = gv
                    parent[v] = u
                    heapq.heappush(heap, (gv * tie + hw[v] if use_hw else gv * tie, v))
    return parent, g, expanded, found


@njit
def _chain(parent, goal):
    """The flat nodes from the start to goal, following parent links."""
    count = 1
    v = goal
    while parent[v] != -1:
        v = parent[v]
        count += 1
    out = np.empty(count, dtype=np.int64)
    v = goal
    for i in range(count - 1, -1, -1):
        out[i] = v
        v = parent[v]
    return out


def _flat(values: np.ndarray | None, dtype) -> np.ndarray:
    if values is None:
        return np.zeros(1, dtype=dtype)
    return np.ascontiguousarray(values, dtype=dtype).ravel()


def grid_search(passable: np.ndarray, start_rc, goal_rc, heuristic: np.ndarray | None = None,
                step_factor: np.ndarray | None = None) -> SearchResult:
    """passable : (H, W) bool.  heuristic : (H, W) `w h` in cells or None (Dijkstra).
    step_factor : (H, W) float >= 1 multiplying the length of a step into a cell, or None (1)."""
    width = passable.shape[1]
    start = int(start_rc[0]) * width + int(start_rc[1])
    goal = int(goal_rc[0]) * width + int(goal_rc[1])
    parent, g, expanded, found = _search(_flat(passable, np.bool_), _flat(heuristic, np.float64),
                                         _flat(step_factor, np.float64), heuristic is not None,
                                         step_factor is not None, start, goal, width, TIE)
    if not found:
        return SearchResult(None, math.inf, int(expanded))
    flat = _chain(parent, goal)
    return SearchResult(np.column_stack([flat // width, flat % width]), float(g[goal]), int(expanded))
