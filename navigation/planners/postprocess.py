"""Path post-processing: line-of-sight shortcuts, then smoothing; neither enters an inscribed cell.

A segment is accepted when points sampled every quarter cell along it fall in cells whose whole
3x3 neighbourhood is traversable: a point between two samples is within an eighth of a cell of
one, so it lies in that sample's cell or a neighbour, and the whole segment stays on traversable
cells. A shortcut must also not raise the cost above the highest cost on the stretch of path it
replaces, so the clearance the planner paid for is kept.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import minimum_filter

from navigation.costmap import Costmap


BLOCKED = 256  # above every cost ceiling: the table's value for cells a segment may not touch


def segment_table(costmap: Costmap, passable: np.ndarray) -> np.ndarray:
    """(H + 2, W + 2) int16: the cost of each cell whose 3x3 neighbourhood is traversable, BLOCKED for
    the others and for a one-cell border outside the map, so one look-up answers both tests."""
    safe = minimum_filter(passable.astype(np.uint8), size=3, mode="constant", cval=0).astype(bool)
    table = np.full((safe.shape[0] + 2, safe.shape[1] + 2), BLOCKED, dtype=np.int16)
    table[1:-1, 1:-1] = np.where(safe, costmap.cost.astype(np.int16), np.int16(BLOCKED))
    return table


def segments_ok(costmap: Costmap, table: np.ndarray, a: np.ndarray, b: np.ndarray, max_cost: np.ndarray,
                samples: int | None = None) -> np.ndarray:
    """Segments a (K, 2) -> b (K, 2) in metres, with a cost ceiling (K,) each -> (K,) bool. Each is
    sampled at `samples` points (default: a quarter cell apart along the longest)."""
    if samples is None:
        length = np.hypot(*(b - a).T)
        samples = int(np.ceil(length.max(initial=0.0) / (0.25 * costmap.resolution_m))) + 2
    t = np.linspace(0.0, 1.0, samples)
    pts = a[:, None, :] + (b - a)[:, None, :] * t[None, :, None]  # (K, n, 2)
    rc = costmap.world_to_grid(pts)
    # Out-of-map samples land on the BLOCKED border (clipped to it when farther out).
    rows = np.clip(rc[..., 0] + 1, 0, table.shape[0] - 1)
    cols = np.clip(rc[..., 1] + 1, 0, table.shape[1] - 1)
    return (table[rows, cols] <= max_cost[:, None]).all(axis=1)


def shortcut(costmap: Costmap, table: np.ndarray, xy: np.ndarray, window: int = 64, batch: int = 4) -> np.ndarray:
    """Greedy line of sight over the path xy (N, 2): from each kept node jump to the last node of the
    visible stretch (up to the first blocked one, at most `window` ahead). Returns the kept nodes (M, 2).
    The stretch is tested in growing batches (4, 8, 16, ...) that stop at the first blocked node, with
    the sampling of the whole window so the answer does not depend on the batching."""
    n = xy.shape[0]
    node_cost = costmap.cost_at(xy).astype(np.int64)
    keep = [0]
    i = 0
    while i < n - 1:
        j_end = min(i + window, n - 1)
        reach = np.hypot(*(xy[i + 1:j_end + 1] - xy[i]).T).max()
        samples = int(np.ceil(reach / (0.25 * costmap.resolution_m))) + 2
        ceiling = np.maximum(np.maximum.accumulate(node_cost[i + 1:j_end + 1]), node_cost[i])
        last, lo, size = i + 1, i + 1, batch  # neighbouring grid nodes are always connected
        while lo <= j_end:
            js = np.arange(lo, min(lo + size, j_end + 1))
            ok = segments_ok(costmap, table, np.repeat(xy[i:i + 1], js.size, axis=0), xy[js],
                             ceiling[js - i - 1], samples)
            ok[js == i + 1] = True
            blocked = np.flatnonzero(~ok)
            if blocked.size:
                last = int(js[blocked[0] - 1]) if blocked[0] > 0 else last
                break
            last, lo, size = int(js[-1]), lo + size, 2 * size
        i = last
        keep.append(i)
    return xy[keep]


def densify(xy: np.ndarray, spacing_m: float) -> np.ndarray:
    """Insert points so that no segment of xy (N, 2) is longer than spacing_m; keeps the vertices."""
    seg = np.diff(xy, axis=0)
    counts = np.maximum(np.ceil(np.hypot(*seg.T) / spacing_m).astype(int), 1)
    t = np.concatenate([np.arange(c) / c for c in counts])
    base = np.repeat(np.arange(seg.shape[0]), counts)
    return np.vstack([xy[base] + seg[base] * t[:, None], xy[-1:]])


def smooth(costmap: Costmap, table: np.ndarray, xy: np.ndarray, iterations: int, data_weight: float = 0.1,
           smooth_weight: float = 0.3) -> np.ndarray:
    """Gradient smoothing of xy (N, 2), end points fixed, in red-black order: the even points move with
    the odd ones held, then the reverse, so a move is judged on its own two segments and undone when
    either would touch an unsafe cell or exceed the path's highest cost."""
    n = xy.shape[0]
    if n < 3 or iterations == 0:
        return xy
    anchor = xy.copy()
    ceiling = np.full(n - 1, int(costmap.cost_at(densify(xy, 0.25 * costmap.resolution_m)).max()))
    out = xy.copy()
    inner = np.arange(1, n - 1)
    for _ in range(iterations):
        for parity in (0, 1):
            idx = inner[inner % 2 == parity]
            lap = out[idx - 1] + out[idx + 1] - 2 * out[idx]
            moved = out[idx] + data_weight * (anchor[idx] - out[idx]) + smooth_weight * lap
            both = segments_ok(costmap, table, np.vstack([out[idx - 1], moved]), np.vstack([moved, out[idx + 1]]),
                               np.concatenate([ceiling[idx - 1], ceiling[idx]]))
            ok = both[: idx.size] & both[idx.size:]
            out[idx[ok]] = moved[ok]
    return out
