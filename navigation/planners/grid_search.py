"""Best-first search on an 8-connected grid: Dijkstra, A* and weighted A* share one loop.

The loop works on flat indices into a grid padded with one blocked cell all round, so a neighbour
is `index + offset` with no bounds test; the per-cell heuristic and step-cost factors are
precomputed with numpy. Ties in f go to the node with the larger g (deeper first), the usual
tie-break that keeps A* from flooding plateaus of equal f (see TIE).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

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


def grid_search(passable: np.ndarray, start_rc, goal_rc, heuristic: np.ndarray | None = None,
                step_factor: np.ndarray | None = None) -> SearchResult:
    """passable : (H, W) bool.  heuristic : (H, W) `w h` in cells or None (Dijkstra).
    step_factor : (H, W) float >= 1 multiplying the length of a step into a cell, or None (1)."""
    h, w = passable.shape
    wp = w + 2
    pad = np.zeros((h + 2, wp), dtype=np.uint8)
    pad[1:-1, 1:-1] = passable
    free = pad.ravel().tobytes()
    n = pad.size

    def padded(values):
        out = np.zeros((h + 2, wp))
        out[1:-1, 1:-1] = values
        return out.ravel().tolist()

    hw = padded(heuristic) if heuristic is not None else None
    factor = padded(step_factor) if step_factor is not None else None
    start = (int(start_rc[0]) + 1) * wp + int(start_rc[1]) + 1
    goal = (int(goal_rc[0]) + 1) * wp + int(goal_rc[1]) + 1
    steps = [(-wp, 1.0), (wp, 1.0), (-1, 1.0), (1, 1.0),
             (-wp - 1, SQRT2), (-wp + 1, SQRT2), (wp - 1, SQRT2), (wp + 1, SQRT2)]

    g = [math.inf] * n
    parent = {start: -1}
    open_ok = bytearray(free)  # free and not yet expanded
    g[start] = 0.0
    heap = [(0.0, start)]
    push, pop = heapq.heappush, heapq.heappop
    expanded = 0
    found = False
    if factor is None:
        factor = [1.0] * n if hw is None else None
    if hw is None:
        hw = [0.0] * n
    while heap:
        u = pop(heap)[1]
        if not open_ok[u]:
            continue
        open_ok[u] = 0
        expanded += 1
        if u == goal:
            found = True
            break
        gu = g[u]
        if factor is None:
            for off, length in steps:
                v = u + off
                if open_ok[v]:
                    gv = gu + length
                    if gv < g[v]:
                        g[v] = gv
                        parent[v] = u
                        push(heap, (gv * TIE + hw[v], v))
        else:
            for off, length in steps:
                v = u + off
                if open_ok[v]:
                    gv = gu + length * factor[v]
                    if gv < g[v]:
                        g[v] = gv
                        parent[v] = u
                        push(heap, (gv * TIE + hw[v], v))
    if not found:
        return SearchResult(None, math.inf, expanded)
    chain = []
    node = goal
    while node != -1:
        chain.append(node)
        node = parent[node]
    flat = np.array(chain[::-1], dtype=np.int64)
    cells = np.column_stack([flat // wp - 1, flat % wp - 1])
    return SearchResult(cells, g[goal], expanded)
