"""2D SLAM on the Intel and FR079 CARMEN logs: `orchard-map LOG` without `--poses` against the
corrected logs, next to the published graph-mapping figures (Kummerle et al. 2009).

Per log:
- trajectory error (ATE after SE(2) alignment) of the SLAM laser poses at the corrected poses'
  scans, and the same for the log's odometry (the peer of the same run);
- relation error (`slam.slam2d_eval.relations`: pairs within 10 s, and pairs within 1 m that lie
  further apart in time), translational mean +- std, next to the published figures;
- the map against the map `orchard-map LOG --poses CORRECTED` builds (same grid settings): the
  share of each map's occupied cells within 1 and 2 cells of the other's, their F1, the IoU;
- CPU time (process time, all threads) of the SLAM and of the whole `build_map`, against the
  log's duration; wall time is printed too but the machine is shared.

    .venv/bin/python benchmarks/slam2d.py [--data ../shared/data] [--logs intel fr079] [--out DIR]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

PUBLISHED_M = {"intel": (0.031, 0.026), "fr079": (0.056, 0.042)}  # graph mapping, Kummerle et al. 2009
LOGS = {"intel": ("intel.clf.bz2", "intel-corrected.log.gz"), "fr079": ("fr079.clf.bz2", "freiburg-079-corrected.log.gz")}


def _laser_xyt(trajectory_path: Path, T_base_laser: np.ndarray) -> np.ndarray:
    from datasets.trajectory_io import read_tum
    from slam.pose2d import from_matrix

    return from_matrix(read_tum(trajectory_path).poses @ T_base_laser)


def evaluate(name: str, data: Path, out: Path) -> dict:
    from datasets.carmen import read_carmen, reference_for_scans
    from datasets.map_io import load_map
    from slam.map_pipeline import MapPipelineConfig, build_map
    from slam.pose2d import from_matrix
    from slam.slam2d_eval import map_agreement, relation_error, relations, se2_alignment, trajectory_error

    raw, corrected = (data / "carmen" / f for f in LOGS[name])
    log = read_carmen(raw)
    idx, ref = reference_for_scans(log, corrected)
    ref_xyt = from_matrix(ref.poses)
    i, j = relations(ref_xyt, ref.stamps_ns)
    row = {"log": name, "duration_s": (log.scan_stamps_ns[-1] - log.scan_stamps_ns[0]) * 1e-9, "relations": len(i)}

    cpu0, wall0 = time.process_time(), time.perf_counter()
    summary = build_map(raw, out / f"{name}-slam")
    row["map_cpu_s"], row["map_wall_s"] = time.process_time() - cpu0, time.perf_counter() - wall0
    row["slam_cpu_s"] = summary["slam2d"]["slam_cpu_s"]
    row.update({k: summary["slam2d"][k] for k in ("keyframes", "loop_closures_accepted", "loop_closures_rejected")})
    est = _laser_xyt(out / f"{name}-slam" / "trajectory.tum", log.T_base_laser)[idx]
    odom = from_matrix(log.scan_laser_poses.poses)[idx]
    for label, xyt in (("slam", est), ("odometry", odom)):
        row[label] = {**trajectory_error(xyt, ref_xyt), **relation_error(xyt, ref_xyt, i, j)}

    build_map(raw, out / f"{name}-corrected", MapPipelineConfig(), poses=corrected)
    alignment = se2_alignment(est, ref_xyt)
    est_grid, ref_grid = load_map(out / f"{name}-slam" / "map.yaml"), load_map(out / f"{name}-corrected" / "map.yaml")
    row["map"] = {**map_agreement(est_grid, ref_grid, alignment, 1), **map_agreement(est_grid, ref_grid, alignment, 2)}
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("ORCHARD_DATA", "../shared/data")))
    parser.add_argument("--logs", nargs="+", default=list(LOGS), choices=list(LOGS))
    parser.add_argument("--out", type=Path, default=Path("/tmp/orchard-slam2d-benchmark"))
    args = parser.parse_args()
    for name in args.logs:
        r = evaluate(name, args.data, args.out)
        s, o, m = r["slam"], r["odometry"], r["map"]
        pub = PUBLISHED_M[name]
        print(f"\n== {name}: {r['duration_s']:.0f} s of data, {r['keyframes']} keyframes, closures "
              f"{r['loop_closures_accepted']} accepted / {r['loop_closures_rejected']} rejected, {r['relations']} relations")
        print(f"relation error, translation: SLAM {s['trans_mean_m']:.4f} +- {s['trans_std_m']:.4f} m "
              f"(published graph mapping {pub[0]:.3f} +- {pub[1]:.3f} m; ratio {s['trans_mean_m'] / pub[0]:.2f}); "
              f"odometry {o['trans_mean_m']:.4f} +- {o['trans_std_m']:.4f} m")
        print(f"relation error, rotation: SLAM {s['rot_mean_deg']:.3f} +- {s['rot_std_deg']:.3f} deg; "
              f"odometry {o['rot_mean_deg']:.3f} +- {o['rot_std_deg']:.3f} deg")
        print(f"ATE (SE(2) aligned): SLAM rmse {s['ate_rmse_m']:.3f} m, max {s['ate_max_m']:.3f} m; "
              f"odometry rmse {o['ate_rmse_m']:.3f} m (ratio {o['ate_rmse_m'] / s['ate_rmse_m']:.0f}x)")
        print(f"map vs corrected-pose map: within 1 cell P {m['precision_1cell']:.3f} R {m['recall_1cell']:.3f} "
              f"F1 {m['f1_1cell']:.3f}; within 2 cells F1 {m['f1_2cell']:.3f}; IoU {m['iou']:.3f}")
        print(f"time: SLAM {r['slam_cpu_s']:.0f} s CPU, whole orchard-map {r['map_cpu_s']:.0f} s CPU "
              f"({r['map_wall_s']:.0f} s wall, shared machine) for {r['duration_s']:.0f} s of data: "
              f"{r['map_cpu_s'] / r['duration_s']:.3f} of real time")


if __name__ == "__main__":
    main()
