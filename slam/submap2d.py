"""Submaps of 2D SLAM: the points of a few keyframe scans placed by their current poses, as a
likelihood field for the correlative search and as points with normals for the refinement."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slam.pose2d import transform_points
from slam.scan_matcher2d import LikelihoodField, likelihood_field
from slam.scan_refine2d import PointsWithNormals, with_normals


@dataclass(frozen=True)
class Submap:
    """field : the likelihood field; points : the same points with normals; keyframes : (K,) the
    keyframe indices it was built from."""

    field: LikelihoodField
    points: PointsWithNormals
    keyframes: np.ndarray


def voxel_subsample(points_xy: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point (the first) per `voxel_m` square: (M, 2) -> (K, 2)."""
    keys = np.floor(points_xy / voxel_m).astype(np.int64)
    _, first = np.unique(keys, axis=0, return_index=True)
    return points_xy[np.sort(first)]


def build_submap(scan_points: list, poses_xyt: np.ndarray, keyframes: np.ndarray, resolution_m: float,
                 sigma_m: float, margin_m: float, n_levels: int, voxel_m: float) -> Submap | None:
    """The submap of `keyframes` (K,): scan_points[k] (M_k, 2) sensor frame, poses_xyt (N, 3).
    None when the keyframes hold no points."""
    world = [transform_points(poses_xyt[k], scan_points[k]) for k in keyframes]  # one transform per scan
    world = [w for w in world if len(w)]
    if not world:
        return None
    points = voxel_subsample(np.vstack(world), voxel_m)
    if len(points) < 3:
        return None
    field = likelihood_field(points, resolution_m, sigma_m, margin_m, n_levels)
    return Submap(field, with_normals(points), np.asarray(keyframes))
