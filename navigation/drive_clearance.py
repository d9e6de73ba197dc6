"""The footprint clearance along a whole drive: per step, its minimum, 5th percentile, and where the
minimum happened; and, where the world can tell it, the exact clearance of the footprint polygon.

`ClearanceTrack` wraps a world's `truth_distance(points_xy)` hook: the closed loop asks it once per
control step with the footprint outline at the true pose, so the track sees every step's clearance.
That hook rounds to the world's cells (5 cm); a world with `polygon_distance(polygon_xy)` (MapWorld)
also gives the distance from the outline's convex hull, the footprint, to the cells' true squares.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull


class ClearanceTrack:
    """A world seen through navigation's hooks (`scan`, `truth_distance`) that records, per call of
    `truth_distance`, the smallest distance (m) and the outline point (x, y) it belongs to, and the
    exact footprint clearance (m) where the world has `polygon_distance`."""

    def __init__(self, world):
        self.world = world
        self.clearance_m: list[float] = []
        self.nearest_xy: list[np.ndarray] = []
        self.exact_m: list[float] = []

    def scan(self, pose: np.ndarray):
        return self.world.scan(pose)

    def truth_distance(self, points_xy: np.ndarray) -> np.ndarray:
        d = np.asarray(self.world.truth_distance(points_xy))
        k = int(np.argmin(d.reshape(-1)))
        points = np.asarray(points_xy, dtype=float).reshape(-1, 2)
        self.clearance_m.append(float(d.reshape(-1)[k]))
        self.nearest_xy.append(points[k].copy())
        if hasattr(self.world, "polygon_distance"):
            self.exact_m.append(self.world.polygon_distance(points[ConvexHull(points).vertices]))
        return d

    def figures(self) -> dict:
        figures = clearance_figures(np.asarray(self.clearance_m), np.asarray(self.nearest_xy).reshape(-1, 2))
        exact = np.asarray(self.exact_m)
        figures["exact_clearance_min_m"] = float(exact.min()) if exact.size else None
        figures["exact_clearance_p5_m"] = float(np.percentile(exact, 5)) if exact.size else None
        return figures


def clearance_figures(clearance_m: np.ndarray, nearest_xy: np.ndarray) -> dict:
    """clearance_m (K,) per step, nearest_xy (K, 2) the footprint point closest to an obstacle ->
    {clearance_min_m, clearance_p5_m, clearance_min_xy, clearance_min_step} (None for an empty drive)."""
    if clearance_m.size == 0:
        return {"clearance_min_m": None, "clearance_p5_m": None, "clearance_min_xy": None, "clearance_min_step": None}
    k = int(np.argmin(clearance_m))
    return {"clearance_min_m": float(clearance_m[k]), "clearance_p5_m": float(np.percentile(clearance_m, 5)),
            "clearance_min_xy": [float(nearest_xy[k, 0]), float(nearest_xy[k, 1])], "clearance_min_step": k}
