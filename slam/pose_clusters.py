"""Clusters of particles (connected cells of the KLD histogram, as Nav2's kd-tree clusters) and the
weighted mean and covariance of the heaviest one, in compiled passes (a filter update needs them
for thousands of particles; numpy's many small steps cost more than the work)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from slam.histogram_cells import lookup, table_bits, yaw_bin


class ClusterStats(NamedTuple):
    mean: np.ndarray          # (3,) x, y, yaw
    covariance: np.ndarray    # (3, 3) over x, y, yaw
    weight: float             # share of the total weight in this cluster
    n_clusters: int
    members: np.ndarray       # (M,) bool, particles of the best cluster


@njit(cache=True)
def _root(parent, a):
    """Union-find root of a, halving the path on the way."""
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit(cache=True)
def _component_labels(ix, iy, it, n_yaw):
    """(M,) label per particle of cell (ix, iy, it) (ix, iy >= 0): cells joined with their 26
    neighbours, yaw index modulo n_yaw; labels 0.. in the order of each component's first cell
    in (ix, iy, it) order."""
    m = ix.shape[0]
    bits = table_bits(m)
    table_key = np.empty(1 << bits, dtype=np.int64)
    table_cell = np.full(1 << bits, -1, dtype=np.int64)
    cell_of = np.empty(m, dtype=np.int64)
    cell_key = np.empty(m, dtype=np.int64)
    n_cells = 0
    for p in range(m):
        key = (ix[p] << 42) | (iy[p] << 21) | it[p]
        slot = lookup(table_key, table_cell, key, bits)
        if table_cell[slot] < 0:
            table_key[slot], table_cell[slot] = key, n_cells
            cell_key[n_cells] = key
            n_cells += 1
        cell_of[p] = table_cell[slot]
    parent = np.arange(n_cells)
    for c in range(n_cells):
        cx, cy, ct = cell_key[c] >> 42, (cell_key[c] >> 21) & ((1 << 21) - 1), cell_key[c] & ((1 << 21) - 1)
        for dx in range(0, 2):   # half the 26 neighbours: each pair of cells is met once from either end
            for dy in range(-dx, 2):
                if cy + dy < 0:
                    continue
                for dt in range(-1 if dx or dy else 1, 2):
                    key = ((cx + dx) << 42) | ((cy + dy) << 21) | ((ct + dt) % n_yaw)
                    d = table_cell[lookup(table_key, table_cell, key, bits)]
                    if d < 0:
                        continue
                    a, b = _root(parent, c), _root(parent, d)
                    if a != b:
                        parent[max(a, b)] = min(a, b)
    first_key = np.full(n_cells, np.iinfo(np.int64).max)
    root = np.empty(n_cells, dtype=np.int64)
    for c in range(n_cells):
        r = _root(parent, c)
        root[c] = r
        first_key[r] = min(first_key[r], cell_key[c])
    roots = np.flatnonzero(first_key < np.iinfo(np.int64).max)
    order = roots[np.argsort(first_key[roots])]
    label_of_root = np.empty(n_cells, dtype=np.int64)
    label_of_root[order] = np.arange(order.shape[0])
    return label_of_root[root[cell_of]]


@njit(cache=True)
def _heaviest_cluster(particles, weights, significant, bin_m, bin_rad):
    """Over the significant particles (indices): (M,) bool members of the heaviest cluster, its
    weight, the number of clusters. Ties go to the cluster whose first cell comes first."""
    m = significant.shape[0]
    n_yaw = np.int64(np.ceil(2.0 * np.pi / bin_rad))
    ix, iy, it = np.empty(m, np.int64), np.empty(m, np.int64), np.empty(m, np.int64)
    for p in range(m):
        x, y, yaw = particles[significant[p], 0], particles[significant[p], 1], particles[significant[p], 2]
        ix[p], iy[p] = np.int64(np.floor(x / bin_m)), np.int64(np.floor(y / bin_m))
        it[p] = yaw_bin(yaw, bin_rad, n_yaw)
    labels = _component_labels(ix - ix.min(), iy - iy.min(), it, n_yaw)
    cluster_weight = np.zeros(labels.max() + 1)
    for p in range(m):
        cluster_weight[labels[p]] += weights[significant[p]]
    best = np.argmax(cluster_weight)
    members = np.zeros(particles.shape[0], dtype=np.bool_)
    for p in range(m):
        members[significant[p]] = labels[p] == best
    return members, cluster_weight[best], np.count_nonzero(cluster_weight)


@njit(cache=True)
def _pose_stats(particles, weights, members):
    """(3,) weighted mean (circular in yaw) and (3, 3) covariance of the member particles."""
    total, x, y, s, c = 0.0, 0.0, 0.0, 0.0, 0.0
    for i in range(particles.shape[0]):
        if members[i]:
            total += weights[i]
    for i in range(particles.shape[0]):
        if members[i]:
            w = weights[i] / total
            x += w * particles[i, 0]
            y += w * particles[i, 1]
            s += w * np.sin(particles[i, 2])
            c += w * np.cos(particles[i, 2])
    mean = np.array([x, y, np.arctan2(s, c)])
    cov = np.zeros((3, 3))
    d = np.empty(3)
    for i in range(particles.shape[0]):
        if members[i]:
            w = weights[i] / total
            d[0], d[1] = particles[i, 0] - mean[0], particles[i, 1] - mean[1]
            d[2] = (particles[i, 2] - mean[2] + np.pi) % (2.0 * np.pi) - np.pi
            for a in range(3):
                for b in range(3):
                    cov[a, b] += w * d[a] * d[b]
    return mean, cov


def best_cluster(particles: np.ndarray, weights: np.ndarray, bin_m: float, bin_rad: float) -> ClusterStats:
    """Statistics of the heaviest cluster of the weighted set (M, 3), (M,)."""
    particles = np.ascontiguousarray(particles, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    # Particles the sensor all but ruled out would bridge the clusters of the ones it kept.
    significant = np.flatnonzero(weights >= 1e-2 * weights.mean())
    members, weight, n_clusters = _heaviest_cluster(particles, weights, significant, float(bin_m), float(bin_rad))
    mean, cov = _pose_stats(particles, weights, members)
    return ClusterStats(mean, cov, float(weight / weights.sum()), int(n_clusters), members)
