"""Figures of 2D SLAM against reference poses and a reference map.

- Trajectory error: positions after the least-squares SE(2) alignment of the estimate onto the
  reference (Umeyama without scale, in the plane).
- Relation error (Kummerle et al. 2009): over relations (i, j) taken from the reference, the
  error of the estimate's relative pose, eps = delta_ref^-1 * delta_est; translational |t(eps)|
  and rotational |theta(eps)|, mean and standard deviation. Relations: pairs consecutive in time
  within `window_s`, and pairs within `near_m` of each other that lie further apart in time
  (revisits), as the published relation sets hold both.
- Map agreement: the occupied cells of two grids of one resolution, the estimate's moved by the
  trajectory alignment: the share of each map's occupied cells within `tolerance_cells` of the
  other's (precision, recall, their F1), and the IoU of the occupied cells.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from slam.pose2d import between, compose, wrap_rad


def se2_alignment(est_xyt: np.ndarray, ref_xyt: np.ndarray) -> np.ndarray:
    """The (3,) pose A minimising sum |A * est_k - ref_k|^2 over the positions (K, 3)."""
    mu_e, mu_r = est_xyt[:, :2].mean(axis=0), ref_xyt[:, :2].mean(axis=0)
    H = (est_xyt[:, :2] - mu_e).T @ (ref_xyt[:, :2] - mu_r)
    theta = np.arctan2(H[0, 1] - H[1, 0], H[0, 0] + H[1, 1])
    c, s = np.cos(theta), np.sin(theta)
    t = mu_r - np.array([[c, -s], [s, c]]) @ mu_e
    return np.array([t[0], t[1], theta])


def trajectory_error(est_xyt: np.ndarray, ref_xyt: np.ndarray) -> dict:
    """ATE of matched poses (K, 3) after SE(2) alignment: rmse/mean/max in m, rotation rmse in deg."""
    aligned = compose(se2_alignment(est_xyt, ref_xyt), est_xyt)
    e = np.linalg.norm(aligned[:, :2] - ref_xyt[:, :2], axis=1)
    r = wrap_rad(aligned[:, 2] - ref_xyt[:, 2])
    return {"ate_rmse_m": float(np.sqrt(np.mean(e ** 2))), "ate_mean_m": float(e.mean()), "ate_max_m": float(e.max()),
            "ate_rot_rmse_deg": float(np.degrees(np.sqrt(np.mean(r ** 2)))), "poses": int(len(e))}


def relations(ref_xyt: np.ndarray, stamps_ns: np.ndarray, window_s: float = 10.0, near_m: float = 1.0,
              max_near: int = 20000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(i (R,), j (R,)) relations of reference poses (K, 3) stamped (K,): every pair with
    0 < t_j - t_i <= window_s, and pairs within near_m that are further apart in time (at most
    `max_near` of them, drawn at random with `seed`)."""
    t_s = (np.asarray(stamps_ns) - stamps_ns[0]) * 1e-9
    ends = np.searchsorted(t_s, t_s + window_s, side="right")
    counts = ends - np.arange(len(t_s)) - 1
    i_time = np.repeat(np.arange(len(t_s)), counts)
    j_time = i_time + 1 + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    pairs = cKDTree(ref_xyt[:, :2]).query_pairs(near_m, output_type="ndarray")
    if len(pairs):
        pairs = pairs[np.abs(t_s[pairs[:, 1]] - t_s[pairs[:, 0]]) > window_s]
    if len(pairs) > max_near:
        pairs = pairs[np.random.default_rng(seed).choice(len(pairs), max_near, replace=False)]
    i = np.concatenate([i_time, pairs[:, 0] if len(pairs) else []]).astype(np.int64)
    j = np.concatenate([j_time, pairs[:, 1] if len(pairs) else []]).astype(np.int64)
    return i, j


def relation_error(est_xyt: np.ndarray, ref_xyt: np.ndarray, i: np.ndarray, j: np.ndarray) -> dict:
    """Translational (m) and rotational (deg) relation errors, mean and std, over relations (i, j)."""
    eps = between(between(ref_xyt[i], ref_xyt[j]), between(est_xyt[i], est_xyt[j]))
    t = np.linalg.norm(eps[:, :2], axis=1)
    r = np.degrees(np.abs(wrap_rad(eps[:, 2])))
    return {"trans_mean_m": float(t.mean()), "trans_std_m": float(t.std()), "trans_max_m": float(t.max()),
            "rot_mean_deg": float(r.mean()), "rot_std_deg": float(r.std()), "relations": int(len(t))}


def occupied_xy(grid) -> np.ndarray:
    """(K, 2) world centres of a grid's occupied cells."""
    rc = np.argwhere(grid.data == 100)
    return grid.grid_to_world(rc)


def map_agreement(est_grid, ref_grid, alignment_xyt: np.ndarray, tolerance_cells: int = 1) -> dict:
    """Occupied-cell agreement of `est_grid` (moved by `alignment_xyt`) with `ref_grid`."""
    res = ref_grid.resolution_m
    est = compose(alignment_xyt, np.column_stack([occupied_xy(est_grid), np.zeros(int((est_grid.data == 100).sum()))]))
    est_xy, ref_xy = est[:, :2], occupied_xy(ref_grid)
    tol_m = (tolerance_cells + 0.5) * res
    precision = float(np.isfinite(cKDTree(ref_xy).query(est_xy, distance_upper_bound=tol_m)[0]).mean())
    recall = float(np.isfinite(cKDTree(est_xy).query(ref_xy, distance_upper_bound=tol_m)[0]).mean())
    f1 = 2 * precision * recall / max(precision + recall, 1e-12)
    ref_occ = ref_grid.data == 100
    rc = ref_grid.world_to_grid(est_xy)
    inside = ref_grid.inside(rc)
    est_occ = np.zeros_like(ref_occ)
    est_occ[rc[inside, 0], rc[inside, 1]] = True
    union = (est_occ | ref_occ).sum() + int((~inside).sum())
    iou = float((est_occ & ref_occ).sum() / max(union, 1))
    return {f"precision_{tolerance_cells}cell": precision, f"recall_{tolerance_cells}cell": recall,
            f"f1_{tolerance_cells}cell": f1, "iou": iou}
