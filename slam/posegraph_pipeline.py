"""`orchard-posegraph`: read a g2o/TORO file, optimise it, write the results folder.

Files: `optimized.g2o` (the input's edges with the optimised vertices, in the input's format),
`posegraph.png` (initial and optimised graphs from above), `rejected_edges.csv` when outlier
rejection dropped edges; the command adds `summary.json` and `config.yaml`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.g2o import read_pose_graph, write_pose_graph
from slam.posegraph import PoseGraphConfig, PoseGraphResult, odometry_edges, optimise_pose_graph

PANEL_SIDE_PX = 800
LOOP_BGR = (170, 170, 170)
ODOMETRY_BGR = (200, 60, 0)
REJECTED_BGR = (40, 40, 220)


def run_posegraph(path, out_dir, config: PoseGraphConfig) -> dict:
    """Optimise the pose graph in `path` and write the results into `out_dir`; returns the summary."""
    path, out_dir = Path(path), Path(out_dir)
    graph = read_pose_graph(path)
    result = optimise_pose_graph(graph, config)
    write_pose_graph(out_dir / "optimized.g2o", graph.with_poses(result.poses))
    draw_posegraph(out_dir / "posegraph.png", graph, result, config)
    outputs = ["optimized.g2o", "posegraph.png"]
    rejected = ~result.inliers
    if rejected.any():
        rows = graph.edges[rejected]
        np.savetxt(out_dir / "rejected_edges.csv", rows, fmt="%d", delimiter=",", header="id_from,id_to", comments="")
        outputs.append("rejected_edges.csv")
    return {"input": str(path), "format": graph.format, "vertices_from_file": graph.vertices_from_file,
            **result.summary, "outputs": outputs}


def _panel(poses_xy: np.ndarray, edge_indices: np.ndarray, loops: np.ndarray, rejected: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 top view: odometry chain, loop edges thin grey, rejected edges red."""
    import cv2

    lo, hi = poses_xy.min(axis=0), poses_xy.max(axis=0)
    span = max(float((hi - lo).max()), 1e-9)
    scale = (PANEL_SIDE_PX - 40) / span
    size = np.ceil((hi - lo) * scale).astype(int) + 40
    uv = np.empty_like(poses_xy)
    uv[:, 0] = 20 + (poses_xy[:, 0] - lo[0]) * scale
    uv[:, 1] = size[1] - 20 - (poses_xy[:, 1] - lo[1]) * scale  # north up
    uv = np.round(uv).astype(np.int32)
    canvas = np.full((size[1], size[0], 3), 255, np.uint8)

    def segments(mask):
        return list(np.stack([uv[edge_indices[mask, 0]], uv[edge_indices[mask, 1]]], axis=1))

    cv2.polylines(canvas, segments(loops & ~rejected), False, LOOP_BGR, 1, cv2.LINE_AA)
    cv2.polylines(canvas, segments(~loops), False, ODOMETRY_BGR, 1, cv2.LINE_AA)
    if rejected.any():
        cv2.polylines(canvas, segments(rejected), False, REJECTED_BGR, 1, cv2.LINE_AA)
    cv2.circle(canvas, tuple(int(c) for c in uv[0]), 5, (0, 0, 0), 2, cv2.LINE_AA)
    # Scale bar: a round number of metres near a fifth of the width.
    metres = 10 ** np.floor(np.log10(span / 5))
    bar = int(round(metres * scale))
    cv2.line(canvas, (20, size[1] - 10), (20 + bar, size[1] - 10), (0, 0, 0), 2)
    cv2.putText(canvas, f"{metres:g} m", (25 + bar, size[1] - 6), 0, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return canvas


def draw_posegraph(path, graph, result: PoseGraphResult, config: PoseGraphConfig) -> None:
    """posegraph.png: the initial and the optimised graph side by side (x-y plane, north up)."""
    from datasets.pictures import side_by_side

    d = graph.dim
    idx = graph.edge_indices
    loops = ~odometry_edges(graph)
    rejected = ~result.inliers
    summary = result.summary
    initial = _panel(result.initial_poses[:, :2, d], idx, loops, np.zeros_like(rejected))
    final = _panel(result.poses[:, :2, d], idx, loops, rejected)
    init_name = f"{config.initialisation} on the GNC inliers" if config.robust.startswith("gnc") else config.initialisation
    side_by_side(path, [initial, final], [
        f"initial ({init_name}): SE-Sync F = {summary['sesync_objective_initial']:.6g}",
        f"optimised: F = {summary['sesync_objective']:.6g}" + (f", {int(rejected.sum())} rejected" if rejected.any() else ""),
    ], height_px=PANEL_SIDE_PX)
