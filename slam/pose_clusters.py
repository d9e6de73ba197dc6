"""Clusters of particles (connected cells of the KLD histogram, as Nav2's kd-tree clusters) and the
weighted mean and covariance of the heaviest one."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy.ndimage import label
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from slam.motion_model import wrap_angle

_NEIGHBOURS_26 = np.ones((3, 3, 3), dtype=bool)


class ClusterStats(NamedTuple):
    mean: np.ndarray          # (3,) x, y, yaw
    covariance: np.ndarray    # (3, 3) over x, y, yaw
    weight: float             # share of the total weight in this cluster
    n_clusters: int
    members: np.ndarray       # (M,) bool, particles of the best cluster


def cluster_labels(particles: np.ndarray, bin_m: float, bin_rad: float) -> np.ndarray:
    """(M,) cluster label per particle (M, 3): histogram cells joined with their 26 neighbours,
    yaw wrapping around."""
    n_yaw = int(np.ceil(2.0 * np.pi / bin_rad))
    ix = np.floor(particles[:, 0] / bin_m).astype(np.int64)
    iy = np.floor(particles[:, 1] / bin_m).astype(np.int64)
    it = np.floor((wrap_angle(particles[:, 2]) + np.pi) / bin_rad).astype(np.int64) % n_yaw
    ix -= ix.min()
    iy -= iy.min()
    occupied = np.zeros((ix.max() + 1, iy.max() + 1, n_yaw), dtype=bool)
    occupied[ix, iy, it] = True
    cells, n = label(occupied, structure=_NEIGHBOURS_26)
    if not (occupied[:, :, 0].any() and occupied[:, :, -1].any()):
        return cells[ix, iy, it]
    # Join the labels that touch across yaw = +-pi (last and first yaw slices, 9 neighbours).
    first = np.pad(cells[:, :, 0], 1)
    last = cells[:, :, -1]
    pairs = []
    for dx in (0, 1, 2):
        for dy in (0, 1, 2):
            other = first[dx:dx + last.shape[0], dy:dy + last.shape[1]]
            touch = (last > 0) & (other > 0) & (last != other)
            pairs.append(np.stack([last[touch], other[touch]]))
    pairs = np.concatenate(pairs, axis=1)
    if pairs.shape[1]:
        graph = coo_matrix((np.ones(pairs.shape[1], dtype=np.int8), (pairs[0], pairs[1])), shape=(n + 1, n + 1))
        _, merged = connected_components(graph, directed=False)
        return merged[cells[ix, iy, it]]
    return cells[ix, iy, it]


def weighted_pose_stats(particles: np.ndarray, weights: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(3,) weighted mean (circular in yaw) and (3, 3) covariance of particles (M, 3)."""
    w = weights / weights.sum()
    yaw = np.arctan2(w @ np.sin(particles[:, 2]), w @ np.cos(particles[:, 2]))
    mean = np.array([w @ particles[:, 0], w @ particles[:, 1], yaw])
    d = particles - mean
    d[:, 2] = wrap_angle(d[:, 2])
    return mean, (d * w[:, None]).T @ d


def best_cluster(particles: np.ndarray, weights: np.ndarray, bin_m: float, bin_rad: float) -> ClusterStats:
    """Statistics of the heaviest cluster of the weighted set (M, 3), (M,)."""
    # Particles the sensor all but ruled out would bridge the clusters of the ones it kept.
    significant = np.flatnonzero(weights >= 1e-2 * weights.mean())
    labels = cluster_labels(particles[significant], bin_m, bin_rad)
    cluster_weight = np.bincount(labels, weights=weights[significant])
    best = int(np.argmax(cluster_weight))
    members = np.zeros(len(particles), dtype=bool)
    members[significant[labels == best]] = True
    mean, cov = weighted_pose_stats(particles[members], weights[members])
    return ClusterStats(mean, cov, float(cluster_weight[best] / weights.sum()),
                        int(np.count_nonzero(cluster_weight)), members)
