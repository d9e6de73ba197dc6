"""Heuristic weights of the planners: `f(n) = g(n) + w(n) h(n)`, h the Euclidean distance to the goal.

The improved A* of the paper (its Eq. 20) has an adaptive weight in [0.5, 1.5] driven by x = d/D,
d the Euclidean distance from the start to the node and D the start-goal distance, x clipped to
[0, 1]. The printed formula and the text disagree (PAPER.md); both are here:
  printed: w = sin^2(pi/2 (1 - x)) + 1/2   (1.5 at the start, 0.5 at the goal)
  text:    w = sin^2(pi/2 x) + 1/2         (0.5 at the start, 1.5 at the goal)
  floored: w = max(printed, 1)             (the printed curve down to 1 at x = 1/2, then A*'s 1)

Why the floor: where w < 1, f = g + w h underestimates more than A*'s, and every node with
g + w h below the path cost is expanded. When the path must detour (orchard lanes: the goal lies
beyond a row, the path is much longer than D), that set covers whole lanes, and every node farther
than D from the start has w = 1/2. The printed reading then floods the goal's side of the map
(10.7x A*'s nodes on the 1000 x 1000 tree grid; 0.88x on 1540 x 480 orchard maps against the
floored 0.33x, paths as close to the optimum). The shape above 1 is the paper's.
"""

from __future__ import annotations

import numpy as np


def weight_printed(x: np.ndarray) -> np.ndarray:
    return np.sin(0.5 * np.pi * (1.0 - x)) ** 2 + 0.5


def weight_text(x: np.ndarray) -> np.ndarray:
    return np.sin(0.5 * np.pi * x) ** 2 + 0.5


def weight_floored(x: np.ndarray) -> np.ndarray:
    return np.maximum(weight_printed(x), 1.0)


WEIGHTS = {"astar": None, "improved-astar-printed": weight_printed, "improved-astar-text": weight_text,
           "improved-astar-floored": weight_floored}


def weighted_heuristic(shape: tuple[int, int], start_rc, goal_rc, kind: str) -> np.ndarray | None:
    """(H, W) float64 `w(n) h(n)` in cells for every cell, or None for Dijkstra (h = 0)."""
    if kind == "dijkstra":
        return None
    rows, cols = np.ogrid[: shape[0], : shape[1]]
    h = np.hypot(rows - goal_rc[0], cols - goal_rc[1])
    weight = WEIGHTS[kind]
    if weight is None:
        return h
    span = max(float(np.hypot(goal_rc[0] - start_rc[0], goal_rc[1] - start_rc[1])), 1e-9)
    x = np.clip(np.hypot(rows - start_rc[0], cols - start_rc[1]) / span, 0.0, 1.0)
    return weight(x) * h
