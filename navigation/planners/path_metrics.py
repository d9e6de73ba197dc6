"""Figures of a planned path: length, smoothness (summed heading change), clearance, headings."""

from __future__ import annotations

import numpy as np

from navigation.costmap import Costmap


def headings_rad(xy: np.ndarray, final_yaw_rad: float | None = None) -> np.ndarray:
    """(N,) heading of the segment leaving each point; the last point keeps the goal yaw when given."""
    if xy.shape[0] < 2:
        return np.array([0.0 if final_yaw_rad is None else final_yaw_rad])
    seg = np.diff(xy, axis=0)
    yaw = np.arctan2(seg[:, 1], seg[:, 0])
    return np.append(yaw, yaw[-1] if final_yaw_rad is None else final_yaw_rad)


def length_m(xy: np.ndarray) -> float:
    return float(np.hypot(*np.diff(xy, axis=0).T).sum())


def smoothness_rad(xy: np.ndarray) -> float:
    """Sum of the absolute heading changes between consecutive segments."""
    seg = np.diff(xy, axis=0)
    seg = seg[np.hypot(*seg.T) > 1e-9]
    if seg.shape[0] < 2:
        return 0.0
    yaw = np.arctan2(seg[:, 1], seg[:, 0])
    return float(np.abs(np.angle(np.exp(1j * np.diff(yaw)))).sum())


def min_clearance_m(costmap: Costmap, xy: np.ndarray) -> float:
    """Smallest distance from the path (sampled every quarter cell) to an obstacle cell's near edge."""
    from navigation.planners.postprocess import densify

    dense = densify(xy, 0.25 * costmap.resolution_m) if xy.shape[0] > 1 else xy
    return float(max(costmap.distance_at(dense).min() - 0.5 * costmap.resolution_m, 0.0))
