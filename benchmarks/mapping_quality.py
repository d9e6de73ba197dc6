"""Map quality on a simulated orchard: ground-truth poses against the odometry's own poses.

Both maps are built by `build_map` from the same bag (a 3-row, 15 m block driven end to end,
generated once into the cache) and judged against the simulator's ground-truth map and tree
list: occupied-cell F1 at 0.05 m matching within 0.10 m (whole map and inside the fence), trunk
recall, free-space accuracy, before and after cleanup. The odometry map lives in the odometry's
own frame; it is taken into the map frame by aligning the first odometry pose with the
ground-truth pose at the same time (no fit over the run).

    .venv/bin/python benchmarks/mapping_quality.py [--seed 0] [--rows 3] [--row-length 15]
    .venv/bin/python benchmarks/mapping_quality.py --cleanup   # orchard cleanup on noisy ground truth

`--cleanup` instead cleans noisy copies of the ground-truth maps of two simulated orchards (3 rows
of 15 m, seed 0; 4 rows of 30 m, seed 1): 300 blobs of 1 x 1 to 3 x 3 cells in the lanes and
headlands (> 0.3 m from structure, > 0.6 m from the row lines), with the tree rows found and with
the generic rules only (the peer: the cleanup before it knew orchards), and prints each pass.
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


def lane_noise(truth, world: dict, count: int, seed: int = 0):
    """A copy of `truth` with `count` blobs (1..3 cells square) in the lanes and headlands."""
    from scipy import ndimage

    rng = np.random.default_rng(seed)
    res = truth.resolution_m
    far = ndimage.distance_transform_edt(truth.data < 65) * res > 0.3 + 3 * res
    xy = truth.grid_to_world(np.indices(truth.shape).reshape(2, -1).T).reshape(truth.shape + (2,))
    x0, x1 = world["row_x_range_m"]
    rows_y = np.array(world["rows_y_m"])
    block = (xy[..., 0] > x0 - 3) & (xy[..., 0] < x1 + 3) & (xy[..., 1] > rows_y.min() - 3) & (xy[..., 1] < rows_y.max() + 3)
    off_row = np.abs(xy[..., 1][..., None] - rows_y).min(axis=-1) > 0.6
    candidates = np.argwhere(far & block & off_row & (truth.data == 0))
    picks = candidates[rng.choice(len(candidates), 4 * count, replace=False)]
    keep = []
    for k, rc in enumerate(picks):  # blobs apart, so that they never merge
        if not keep or np.abs(picks[keep] - rc).max(axis=1).min() >= 6:
            keep.append(k)
        if len(keep) == count:
            break
    data = truth.data.copy()
    for (r, c), size in zip(picks[keep], rng.integers(1, 4, len(keep))):
        data[r:r + size, c:c + size] = 100
    return truth.with_data(data)


def cleanup_benchmark() -> None:
    from datasets.map_io import load_map
    from datasets.sim import cached_run
    from mapping.cleanup import clean_map
    from mapping.config import CleanupConfig
    from mapping.quality import trunk_recall

    for seed, world_cfg in ((0, {"rows": 3, "row_length_m": 15.0}), (1, {"rows": 4, "row_length_m": 30.0})):
        run = cached_run("orchard-rows", None, seed, world=world_cfg)
        truth = load_map(run / "ground_truth_map.yaml")
        world = yaml.safe_load((run / "world.yaml").read_text())["world"]
        noisy = lane_noise(truth, world, 300)
        noise = (noisy.data == 100) & (truth.data != 100)
        known = truth.data >= 0
        for label, orchard in (("rows found", True), ("generic rules (peer)", False)):
            t0 = time.perf_counter()
            cleaned, report = clean_map(noisy, CleanupConfig(boundary="none", leak_width_m=0.0, orchard=orchard))
            wall = time.perf_counter() - t0
            removed = (noise & (cleaned.data != 100)).sum() / noise.sum()
            touched = ((cleaned.data != truth.data) & ~noise & known).sum() / known.sum()
            trunks = trunk_recall(cleaned, [t["xy"] for t in world["trees"]], [t["trunk_radius_m"] for t in world["trees"]])
            print(f"seed {seed}, {world_cfg['rows']} rows, {label:22s}: rows {report['rows']['rows']}, noise removed "
                  f"{removed:.4f}, trunks {trunks['recall']:.3f}, true cells touched {touched:.5f}, {wall:.2f} s")
            print(f"    passes: {report['passes']}")
    print("targets: noise removed >= 0.99, trunks 1.000, true cells touched < 0.005")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rows", type=int, default=3)
    parser.add_argument("--row-length", type=float, default=15.0)
    parser.add_argument("--cleanup", action="store_true", help="orchard cleanup on noisy ground-truth maps")
    args = parser.parse_args()
    if args.cleanup:
        cleanup_benchmark()
        return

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
