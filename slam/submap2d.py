"""Submaps of 2D SLAM: the points of a few keyframe scans placed by their current poses, as a
likelihood field for the correlative search and as points with normals for the refinement.

Only points that another keyframe, seen from elsewhere, confirms enter a submap
(`confirmed_by_another_view`): returns that travel with the sensor do not. A planar scan cut from
a 3D sweep's height band (pointcloud_to_laserscan) holds the ground wherever it rises into the
band: arcs around the sensor at a near-constant range, which a match would hold still while the
robot drives (in an orchard lane a quarter of the points, the match short by up to 4 %).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from slam.pose2d import transform_points, wrap_rad
from slam.scan_matcher2d import LikelihoodField, likelihood_field
from slam.scan_refine2d import PointsWithNormals, with_normals

NEIGHBOURS = 16  # nearest points searched for a confirming one (a keyframe's own come first)
VIEW_SECTORS = 72  # bearing sectors of 5 deg: where a keyframe had returns


@dataclass(frozen=True)
class Submap:
    """field : the likelihood field; points : the same points with normals; keyframes : (K,) the
    keyframe indices it was built from."""

    field: LikelihoodField
    points: PointsWithNormals
    keyframes: np.ndarray


def voxel_subsample(points_xy: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point (the first) per `voxel_m` square: (M, 2) -> (K, 2)."""
    return points_xy[first_per_voxel(points_xy, voxel_m)]


def first_per_voxel(points_xy: np.ndarray, voxel_m: float) -> np.ndarray:
    """(K,) ascending indices of the first point in each `voxel_m` square of the points (M, 2)."""
    keys = np.floor(points_xy / voxel_m).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return np.sort(first)


def confirmed_by_another_view(points_xy: np.ndarray, labels: np.ndarray, query: np.ndarray, poses_xyt: np.ndarray,
                              radius_m: float, baseline_m: float) -> np.ndarray:
    """(Q,) whether each queried point (indices into the world points (M, 2) of keyframes
    `labels` (M,), sensor poses (K, 3)) has a point of a keyframe at least `baseline_m` away
    within `radius_m`, or lies outside the view of every such keyframe (a 180 deg laser turning
    on the spot sees what none saw before). A keyframe without such a partner keeps all."""
    far = np.linalg.norm(poses_xyt[:, None, :2] - poses_xyt[None, :, :2], axis=2) >= baseline_m   # (K, K)
    own = labels[query]
    dist, idx = cKDTree(points_xy).query(points_xy[query], k=NEIGHBOURS, distance_upper_bound=radius_m)
    found = np.isfinite(dist)
    partner = np.zeros(dist.shape, bool)
    partner[found] = far[own[np.nonzero(found)[0]], labels[idx[found]]]
    keep = partner.any(axis=1)
    doubtful = np.flatnonzero(~keep)  # a few: the view test only for them
    seen = in_view(points_xy, labels, poses_xyt, points_xy[query[doubtful]])
    keep[doubtful] = ~(seen & far[:, own[doubtful]]).any(axis=0)
    return keep


def in_view(points_xy: np.ndarray, labels: np.ndarray, poses_xyt: np.ndarray, probe_xy: np.ndarray) -> np.ndarray:
    """(K, P): whether each probe point (P, 2) lies in keyframe k's view: in a bearing sector (or
    next to one) where k has points of its own (labels == k), no further than its furthest."""
    offsets = probe_xy[None] - poses_xyt[:, None, :2]                                        # (K, P, 2)
    sector = _sector(np.arctan2(offsets[..., 1], offsets[..., 0]) - poses_xyt[:, None, 2])
    own = points_xy - poses_xyt[labels, :2]
    own_sector = _sector(np.arctan2(own[:, 1], own[:, 0]) - poses_xyt[labels, 2])
    seen = np.zeros((len(poses_xyt), VIEW_SECTORS + 2), bool)                                # padded by one
    seen[labels, 1 + own_sector] = True
    seen[:, 0], seen[:, -1] = seen[:, -2], seen[:, 1]                                        # wrap around
    reach = np.zeros(len(poses_xyt))
    np.maximum.at(reach, labels, np.linalg.norm(own, axis=1))
    rows = np.arange(len(poses_xyt))[:, None]
    near_seen = seen[rows, sector] | seen[rows, sector + 1] | seen[rows, sector + 2]
    return near_seen & (np.linalg.norm(offsets, axis=2) <= reach[:, None])


def _sector(bearing_rad: np.ndarray) -> np.ndarray:
    return (np.floor(wrap_rad(bearing_rad) / (2 * np.pi) * VIEW_SECTORS).astype(np.int64) + VIEW_SECTORS // 2) % VIEW_SECTORS


def refinement_points(scan_points: list, poses_xyt: np.ndarray, keyframes, voxel_m: float, confirm_radius_m: float,
                      confirm_baseline_m: float) -> PointsWithNormals | None:
    """The confirmed points of `keyframes` with normals, for the refinement alone (no likelihood
    field; see `build_submap`); None under 3 points."""
    points = submap_points(scan_points, poses_xyt, keyframes, voxel_m, confirm_radius_m, confirm_baseline_m)
    return with_normals(points) if points is not None else None


def submap_points(scan_points: list, poses_xyt: np.ndarray, keyframes, voxel_m: float, confirm_radius_m: float = 0.0,
                  confirm_baseline_m: float = 0.0) -> np.ndarray | None:
    """(P, 2) world points of `keyframes` (see `build_submap`); None under 3."""
    keyframes = [k for k in keyframes if len(scan_points[k])]
    if not keyframes:
        return None
    world = np.vstack([transform_points(poses_xyt[k], scan_points[k]) for k in keyframes])  # one transform per scan
    keep = first_per_voxel(world, voxel_m)
    if confirm_radius_m > 0 and len(keyframes) > 1:
        labels = np.repeat(np.arange(len(keyframes)), [len(scan_points[k]) for k in keyframes])
        keep = keep[confirmed_by_another_view(world, labels, keep, poses_xyt[keyframes], confirm_radius_m,
                                              confirm_baseline_m)]
    return world[keep] if len(keep) >= 3 else None


def build_submap(scan_points: list, poses_xyt: np.ndarray, keyframes: np.ndarray, resolution_m: float,
                 sigma_m: float, margin_m: float, n_levels: int, voxel_m: float,
                 confirm_radius_m: float = 0.0, confirm_baseline_m: float = 0.0) -> Submap | None:
    """The submap of `keyframes` (K,): scan_points[k] (M_k, 2) sensor frame, poses_xyt (N, 3),
    one point per `voxel_m`. With `confirm_radius_m` > 0 only the points another view confirms
    (`confirmed_by_another_view`). None when the keyframes hold no points."""
    points = submap_points(scan_points, poses_xyt, keyframes, voxel_m, confirm_radius_m, confirm_baseline_m)
    if points is None:
        return None
    field = likelihood_field(points, resolution_m, sigma_m, margin_m, n_levels)
    return Submap(field, with_normals(points), np.asarray([k for k in keyframes if len(scan_points[k])]))
