"""How good a built map is against a reference map of the same frame.

Occupied cells match within `match_radius_m` (distance between cell centres, computed with
Euclidean distance transforms, so the two maps need not share their geometry). Precision: the
estimate's occupied cells near a reference occupied cell; recall: the reference's occupied cells
near an estimated one. Free-space accuracy: of the reference cells the estimate calls free or
occupied, the share it calls the same.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from datasets.records import OccupancyGrid


def _distance_to_occupied_m(grid: OccupancyGrid) -> np.ndarray:
    """(H, W) metres from each cell centre to the nearest occupied cell centre (inf when none)."""
    occupied = grid.data >= 65
    if not occupied.any():
        return np.full(grid.shape, np.inf)
    return ndimage.distance_transform_edt(~occupied) * grid.resolution_m


def _sample(grid: OccupancyGrid, values: np.ndarray, xy: np.ndarray, outside) -> np.ndarray:
    rc = grid.world_to_grid(xy)
    inside = grid.inside(rc)
    out = np.full(xy.shape[0], outside, dtype=values.dtype)
    out[inside] = values[rc[inside, 0], rc[inside, 1]]
    return out


def _centres(grid: OccupancyGrid, mask: np.ndarray) -> np.ndarray:
    return grid.grid_to_world(np.argwhere(mask))


def _moved(xy: np.ndarray, T: np.ndarray | None) -> np.ndarray:
    """(N, 2) points through a (3, 3) planar transform (None: unchanged)."""
    return xy if T is None else xy @ T[:2, :2].T + T[:2, 2]


def compare_maps(estimate: OccupancyGrid, reference: OccupancyGrid, match_radius_m: float = 0.10,
                 region: np.ndarray | None = None, T_ref_est: np.ndarray | None = None) -> dict:
    """Occupied-cell precision, recall and F1, and free-space accuracy.

    region : (H, W) bool on the reference grid, the cells that count (default: all).
    T_ref_est : (4, 4) or (3, 3) planar transform from the estimate's frame into the reference's
    (default: the same frame); only its 2D rotation and translation are used.
    """
    T = None
    if T_ref_est is not None:
        T_ref_est = np.asarray(T_ref_est, dtype=np.float64)
        T = np.eye(3)
        T[:2, :2], T[:2, 2] = T_ref_est[:2, :2], T_ref_est[:2, -1]
    T_est_ref = None if T is None else np.linalg.inv(T)
    region = np.ones(reference.shape, bool) if region is None else np.asarray(region, bool)
    ref_occ = (reference.data >= 65) & region
    est_occ_xy = _moved(_centres(estimate, estimate.data >= 65), T)
    # the estimate's occupied cells inside the counted region of the reference
    in_region = _sample(reference, region, est_occ_xy, False)
    est_occ_xy = est_occ_xy[in_region]
    near_ref = _sample(reference, _distance_to_occupied_m(reference), est_occ_xy, np.inf) <= match_radius_m + 1e-9
    near_est = _sample(estimate, _distance_to_occupied_m(estimate), _moved(_centres(reference, ref_occ), T_est_ref),
                       np.inf) <= match_radius_m + 1e-9
    precision = float(near_ref.mean()) if near_ref.size else 0.0
    recall = float(near_est.mean()) if near_est.size else 0.0
    f1 = 2 * precision * recall / (precision + recall) if precision + recall > 0 else 0.0

    ref_xy = _centres(reference, region)
    ref_class = reference.data[region]
    est_class = _sample(estimate, estimate.data, _moved(ref_xy, T_est_ref), np.int8(-1))
    known = (est_class >= 0) & (ref_class >= 0)
    ref_free, est_free = ref_class[known] <= 20, est_class[known] <= 20
    return {
        "precision": precision, "recall": recall, "f1": f1, "match_radius_m": match_radius_m,
        "estimated_occupied": int(near_ref.size), "reference_occupied": int(near_est.size),
        "free_accuracy": float((ref_free == est_free).mean()) if known.any() else 0.0,
        "free_precision": float(ref_free[est_free].mean()) if est_free.any() else 0.0,
        "known_share": float(known.mean()) if known.size else 0.0,
    }


def trunk_recall(estimate: OccupancyGrid, trunks_xy: np.ndarray, trunk_radius_m: np.ndarray,
                 match_radius_m: float = 0.10, T_est_ref: np.ndarray | None = None) -> dict:
    """Share of trunks (N, 2) with an occupied cell within their radius + `match_radius_m`.

    T_est_ref : (4, 4) planar transform taking the trunk positions into the estimate's frame."""
    trunks_xy = np.asarray(trunks_xy, float).reshape(-1, 2)
    if T_est_ref is not None:
        T_est_ref = np.asarray(T_est_ref, dtype=np.float64)
        trunks_xy = trunks_xy @ T_est_ref[:2, :2].T + T_est_ref[:2, -1]
    distance = _sample(estimate, _distance_to_occupied_m(estimate), trunks_xy, np.inf)
    found = distance <= np.asarray(trunk_radius_m, float) + match_radius_m + 1e-9
    return {"trunks": int(found.size), "found": int(found.sum()), "recall": float(found.mean()) if found.size else 0.0}
