"""Pose graphs: the SE-Sync objective on the shared benchmark files against the published optima
(SE-Sync, IJRR 2019), from the chordal relaxation and from the odometry chain, the full-information
g2o optimum beside it, times (target under 10 s each on 2 cores), and plain GTSAM as the peer:
`gtsam.readG2o` + Levenberg-Marquardt from the file's vertices (the odometry chain where the file
has none). Then outlier robustness: 10 % random wrong loop edges added to intel and manhattan
(3 seeds), GNC, RMSE of the positions to the optimum without them (target 0.1 m); on intel seed 0
GTSAM's GncLMOptimizer as the first stage is the peer.

Run: .venv/bin/python benchmarks/posegraph.py [--quick]   (--quick: one outlier seed)
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from datasets.g2o import odometry_chain_poses, read_pose_graph
from slam.posegraph import PoseGraphConfig, from_values, optimise_pose_graph, to_values
from slam.posegraph_outliers import add_wrong_loop_edges
from slam.sesync_objective import sesync_objective

DATA = Path(os.environ.get("ORCHARD_DATA", Path(__file__).resolve().parents[2] / "shared" / "data")) / "posegraphs"
PUBLISHED = {"intel": 52.35, "CSAIL": 31.70, "manhattan": 6432.0, "parking-garage": 1.263, "sphere2500": 1687.0}
OUTLIER_FILES = ("intel", "manhattan")
OUTLIER_FRACTION = 0.10


def gtsam_peer(path: Path, graph) -> tuple[float, float]:
    """(SE-Sync objective, seconds) of GTSAM's own g2o reader and LM, full information."""
    import gtsam

    t0 = time.perf_counter()
    factors, initial = gtsam.readG2o(str(path), graph.dim == 3)
    if initial.size() == 0:  # no VERTEX lines: the odometry chain, as ours
        initial = to_values(odometry_chain_poses(graph))
    Prior = gtsam.PriorFactorPose2 if graph.dim == 2 else gtsam.PriorFactorPose3
    first = initial.atPose2(0) if graph.dim == 2 else initial.atPose3(0)
    factors.add(Prior(0, first, gtsam.noiseModel.Isotropic.Sigma(3 if graph.dim == 2 else 6, 1e-6)))
    values = gtsam.LevenbergMarquardtOptimizer(factors, initial, gtsam.LevenbergMarquardtParams()).optimize()
    seconds = time.perf_counter() - t0
    poses = from_values(values, len(graph.ids), graph.dim)
    return sesync_objective(poses, graph.edge_indices, graph.measurements, graph.information), seconds


def optima() -> None:
    print(f"{'file':15s} {'published':>10s} {'chordal':>10s} {'rel':>8s} {'time_s':>7s} {'odometry':>10s} {'rel':>8s} "
          f"{'time_s':>7s} {'full-info':>10s} {'time_s':>7s} {'gtsam':>10s} {'time_s':>7s} {'ratio':>6s}")
    for name, published in PUBLISHED.items():
        path = DATA / f"{name}.g2o"
        if not path.exists():
            print(f"{name:15s} missing: {path}")
            continue
        t0 = time.perf_counter()
        graph = read_pose_graph(path)
        read_s = time.perf_counter() - t0
        row = [f"{name:15s} {published:10.4g}"]
        for init in ("chordal", "odometry"):
            t0 = time.perf_counter()
            result = optimise_pose_graph(graph, PoseGraphConfig(initialisation=init, isotropic=True))
            seconds = time.perf_counter() - t0 + read_s
            F = result.summary["sesync_objective"]
            row.append(f"{F:10.6g} {100 * (F - published) / published:+7.3f}% {seconds:7.2f}")
        t0 = time.perf_counter()
        full = optimise_pose_graph(graph, PoseGraphConfig(isotropic=False))
        ours_s = time.perf_counter() - t0 + read_s
        peer_F, peer_s = gtsam_peer(path, graph)
        row.append(f"{full.summary['sesync_objective']:10.6g} {ours_s:7.2f} {peer_F:10.6g} {peer_s:7.2f} {ours_s / peer_s:6.2f}")
        print(" ".join(row), flush=True)
    print("chordal/odometry: the isotropic problem from each start (rel: to the published optimum; time includes reading);")
    print("full-info: our LM on the g2o cost (SE-Sync objective of its optimum); gtsam: readG2o + LM on the same cost; ratio: our time / gtsam's")


def outliers(seeds: int) -> None:
    print(f"\n{OUTLIER_FRACTION:.0%} wrong loop edges, GNC (isotropic problem):")
    print(f"{'file':10s} {'seed':>4s} {'wrong':>6s} {'caught':>6s} {'true_lost':>9s} {'rmse_m':>8s} {'plain_rmse_m':>12s} {'time_s':>7s}")
    for name in OUTLIER_FILES:
        path = DATA / f"{name}.g2o"
        if not path.exists():
            print(f"{name:10s} missing: {path}")
            continue
        graph = read_pose_graph(path)
        clean = optimise_pose_graph(graph, PoseGraphConfig(isotropic=True)).poses
        d = graph.dim
        for seed in range(seeds):
            corrupted, wrong = add_wrong_loop_edges(graph, OUTLIER_FRACTION, seed)
            t0 = time.perf_counter()
            result = optimise_pose_graph(corrupted, PoseGraphConfig(isotropic=True, robust="gnc"))
            seconds = time.perf_counter() - t0
            plain = optimise_pose_graph(corrupted, PoseGraphConfig(isotropic=True, max_iterations=20)).poses
            rmse = lambda P: np.sqrt(np.mean(np.sum((P[:, :d, d] - clean[:, :d, d]) ** 2, axis=1)))  # noqa: E731
            rejected = ~result.inliers
            print(f"{name:10s} {seed:4d} {int(wrong.sum()):6d} {int((rejected & wrong).sum()):6d} "
                  f"{int((rejected & ~wrong).sum()):9d} {rmse(result.poses):8.4f} {rmse(plain):12.3f} {seconds:7.2f}", flush=True)
            if name == "intel" and seed == 0:  # the peer: GTSAM's GncLMOptimizer as the first stage
                t0 = time.perf_counter()
                peer = optimise_pose_graph(corrupted, PoseGraphConfig(isotropic=True, robust="gnc-gtsam"))
                peer_s = time.perf_counter() - t0
                lost = ~peer.inliers
                print(f"{'  gnc-gtsam':10s} {seed:4d} {int(wrong.sum()):6d} {int((lost & wrong).sum()):6d} "
                      f"{int((lost & ~wrong).sum()):9d} {rmse(peer.poses):8.4f} {'':12s} {peer_s:7.2f}"
                      f"  (ours / gtsam time {seconds / peer_s:.2f})", flush=True)
    print("caught: wrong edges rejected; true_lost: true edges rejected; plain: LM without rejection (20 iterations)")


if __name__ == "__main__":
    optima()
    outliers(1 if "--quick" in sys.argv else 3)
