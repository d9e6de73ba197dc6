"""Wrong loop closures added to a pose graph, to measure how well an optimiser rejects them."""

from __future__ import annotations

import numpy as np

from datasets.g2o import PoseGraph, quaternion_xyzw_to_matrices, se2_matrices


def add_wrong_loop_edges(graph: PoseGraph, fraction: float, seed: int = 0,
                         max_translation_m: float = 5.0) -> tuple[PoseGraph, np.ndarray]:
    """`graph` with round(fraction * edges) random loop edges appended, and the (M',) outlier mask.

    Each wrong edge joins two random vertices more than one id apart with a random relative pose
    (translation uniform in +-max_translation_m per axis, rotation uniform) and the information
    of the graph's median true loop edge (by trace) (of all edges when it has none): as confident as
    a real closure, so a threshold on the information cannot tell them apart.
    """
    rng = np.random.default_rng(seed)
    n, d = len(graph.ids), graph.dim
    count = int(round(fraction * len(graph.edges)))
    i = rng.integers(0, n, size=4 * count + 8)
    j = rng.integers(0, n, size=4 * count + 8)
    keep = np.abs(i - j) > 1
    i, j = i[keep][:count], j[keep][:count]
    t = rng.uniform(-max_translation_m, max_translation_m, size=(count, d))
    if d == 2:
        measurements = se2_matrices(np.column_stack([t, rng.uniform(-np.pi, np.pi, count)]))
    else:
        measurements = np.tile(np.eye(4), (count, 1, 1))
        measurements[:, :3, :3] = quaternion_xyzw_to_matrices(rng.normal(size=(count, 4)))
        measurements[:, :3, 3] = t
    loops = np.abs(graph.edges[:, 1] - graph.edges[:, 0]) != 1
    pool = graph.information[loops] if loops.any() else graph.information
    traces = np.trace(pool, axis1=1, axis2=2)
    median = pool[np.argsort(traces)[len(traces) // 2]]
    information = np.repeat(median[None], count, axis=0)
    edges = np.column_stack([graph.ids[i], graph.ids[j]])
    out = graph.with_edges(np.concatenate([graph.edges, edges]),
                           np.concatenate([graph.measurements, measurements]),
                           np.concatenate([graph.information, information]))
    mask = np.zeros(len(out.edges), dtype=bool)
    mask[len(graph.edges):] = True
    return out, mask
