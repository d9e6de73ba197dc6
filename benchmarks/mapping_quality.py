"""Map quality on a simulated orchard: ground-truth poses against the odometry's own poses.

Both maps are built by `build_map` from the same bag (a 3-row, 15 m block driven end to end,
generated once into the cache) and judged against the simulator's ground-truth map and tree
list: occupied-cell F1 at 0.05 m matching within 0.10 m (whole map and inside the fence), trunk
recall, free-space accuracy, before and after cleanup. The odometry map lives in the odometry's
own frame; it is taken into the map frame by aligning the first odometry pose with the
ground-truth pose at the same time (no fit over the run).

    .venv/bin/python benchmarks/mapping_quality.py [--seed 0] [--rows 3] [--row-length 15]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml


def judge(out: Path, truth, world: dict, T_map_frame: np.ndarray) -> dict:
    from datasets.map_io import load_map
    from datasets.transforms import invert
    from mapping.quality import compare_maps, trunk_recall

    x0, y0, x1, y1 = world["fence_bounds_xy_m"]
    xy = truth.grid_to_world(np.indices(truth.shape).reshape(2, -1).T).reshape(truth.shape + (2,))
    inside = (xy[..., 0] > x0 + 0.5) & (xy[..., 0] < x1 - 0.5) & (xy[..., 1] > y0 + 0.5) & (xy[..., 1] < y1 - 0.5)
    trees = world["trees"]
    rows = {}
    for name in ("map", "map_clean"):
        grid = load_map(out / f"{name}.yaml")
        whole = compare_maps(grid, truth, 0.10, T_ref_est=T_map_frame)
        fenced = compare_maps(grid, truth, 0.10, inside, T_ref_est=T_map_frame)
        trunks = trunk_recall(grid, [t["xy"] for t in trees], [t["trunk_radius_m"] for t in trees], 0.10,
                              T_est_ref=invert(T_map_frame))
        rows[name] = {"f1": whole["f1"], "precision": whole["precision"], "recall": whole["recall"],
                      "f1_inside_fence": fenced["f1"], "trunk_recall": trunks["recall"],
                      "free_accuracy": whole["free_accuracy"]}
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rows", type=int, default=3)
    parser.add_argument("--row-length", type=float, default=15.0)
    args = parser.parse_args()

    from datasets.map_io import load_map
    from datasets.sim import cached_run
    from slam.map_pipeline import build_map

    run = cached_run("orchard-rows", None, args.seed, world={"rows": args.rows, "row_length_m": args.row_length})
    world = yaml.safe_load((run / "world.yaml").read_text())["world"]
    truth = load_map(run / "ground_truth_map.yaml")
    from datasets.trajectory_io import read_tum
    from datasets.transforms import invert
    from slam.map_pipeline import poses_at

    ground_truth = read_tum(run / "ground_truth.tum")
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, poses in (("ground-truth poses", run / "ground_truth.tum"), ("odometry poses", None)):
            out = Path(tmp) / label.replace(" ", "_")
            t0 = time.perf_counter()
            summary = build_map(run / "bag", out, poses=poses)
            wall = time.perf_counter() - t0
            T = np.eye(4)
            if poses is None:
                odometry = read_tum(out / "trajectory.tum")
                _, T_map_base = poses_at(ground_truth, odometry.stamps_ns[:1], 10**9)
                T = T_map_base[0] @ invert(odometry.poses[0])
            results[label] = judge(out, truth, world, T)
            print(f"{label}: {summary['scans_mapped']} scans, grid {summary['grid_s']:.1f} s, total {wall:.1f} s"
                  + (f", odometry {summary.get('odometry_s', 0.0):.1f} s" if poses is None else ""))
    print(f"\n{'map':34s} {'F1':>6s} {'prec':>6s} {'recall':>6s} {'F1 fence':>9s} {'trunks':>7s} {'free acc':>9s}")
    for label, rows in results.items():
        for name, r in rows.items():
            print(f"{label + ' / ' + name:34s} {r['f1']:6.3f} {r['precision']:6.3f} {r['recall']:6.3f} "
                  f"{r['f1_inside_fence']:9.3f} {r['trunk_recall']:7.3f} {r['free_accuracy']:9.3f}")
    gt, odo = results["ground-truth poses"]["map_clean"], results["odometry poses"]["map_clean"]
    print(f"\nodometry / ground-truth poses, cleaned map: F1 ratio {odo['f1'] / max(gt['f1'], 1e-9):.3f}, "
          f"trunk recall ratio {odo['trunk_recall'] / max(gt['trunk_recall'], 1e-9):.3f} "
          f"(targets: F1 >= 0.9, trunk recall >= 0.95)")


if __name__ == "__main__":
    main()
