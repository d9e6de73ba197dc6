"""2D SLAM on the Intel and FR079 CARMEN logs: `orchard-map LOG` without `--poses` against the
corrected logs, next to the published graph-mapping figures (Kummerle et al. 2009).

Per log:
- trajectory error (ATE after SE(2) alignment) of the SLAM laser poses at the corrected poses'
  scans, and the same for the log's odometry (the peer of the same run) and for the SLAM without
  loop closures (what the closures add);
- relation error (`slam.slam2d_eval.relations`: pairs within 10 s, and pairs within 1 m that lie
  further apart in time), translational mean +- std, next to the published figures;
- the map against the map `orchard-map LOG --poses CORRECTED` builds (same grid settings): the
  share of each map's occupied cells within 1 and 2 cells of the other's, their F1, the IoU;
- the reference's own floor: on relations whose two scans overlap well (70 % of the points within
  0.1 m after alignment), the pose of direct pairwise point-to-line ICP differs from the
  corrected relation by this much; the SLAM's relation is compared with the ICP one too;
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


def reference_floor(log, idx, ref_xyt, est_xyt, i, j, samples: int = 600, seed: int = 0) -> dict:
    """Pairwise ICP on well-overlapping relations: mean |ICP - reference| and |SLAM - ICP| (m)."""
    from slam.pose2d import between
    from slam.scan_refine2d import refine_pose, with_normals
    from slam.slam2d import scan_points
    from slam.slam2d_config import Slam2dConfig

    cfg, loose = Slam2dConfig(), np.array([10.0, 10.0, 3.0])
    pick = np.random.default_rng(seed).choice(len(i), min(samples, len(i)), replace=False)
    ref_err, slam_err = [], []
    for a, b in zip(i[pick], j[pick]):  # one registration per sampled relation
        sa, sb = log.scans[idx[a]], log.scans[idx[b]]
        pa = scan_points(sa.ranges_m, sa.angles_rad, sa.valid_mask(), cfg)
        pb = scan_points(sb.ranges_m, sb.angles_rad, sb.valid_mask(), cfg)
        if len(pa) < 10 or len(pb) < 10:
            continue
        submap, d = with_normals(pa), between(ref_xyt[a], ref_xyt[b])
        fit = refine_pose(submap, pb, d, d, loose, max_distance_m=0.3, iterations=30)
        fit = refine_pose(submap, pb, fit.pose_xyt, fit.pose_xyt, loose, max_distance_m=0.1, iterations=30)
        if fit.inlier_share < 0.7:
            continue
        ref_err.append(np.hypot(*between(d, fit.pose_xyt)[:2]))
        slam_err.append(np.hypot(*between(fit.pose_xyt, between(est_xyt[a], est_xyt[b]))[:2]))
    return {"pairs": len(ref_err), "icp_vs_reference_m": float(np.mean(ref_err)),
            "icp_vs_reference_std_m": float(np.std(ref_err)), "slam_vs_icp_m": float(np.mean(slam_err))}


def evaluate(name: str, data: Path, out: Path) -> dict:
    from datasets.carmen import read_carmen, reference_for_scans
    from datasets.map_io import load_map
    from slam.map_pipeline import MapPipelineConfig, build_map
    from slam.pose2d import compose, from_matrix, to_matrix4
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
    front = _front_end_alone(log)[idx]
    for label, xyt in (("slam", est), ("odometry", odom), ("front_end", front)):
        row[label] = {**trajectory_error(xyt, ref_xyt), **relation_error(xyt, ref_xyt, i, j)}

    row["floor"] = reference_floor(log, idx, ref_xyt, est, i, j)
    build_map(raw, out / f"{name}-corrected", MapPipelineConfig(), poses=corrected)
    alignment = se2_alignment(est, ref_xyt)
    est_grid, ref_grid = load_map(out / f"{name}-slam" / "map.yaml"), load_map(out / f"{name}-corrected" / "map.yaml")
    row["map_outputs"] = {**map_agreement(est_grid, ref_grid, alignment, 1),
                          **map_agreement(est_grid, ref_grid, alignment, 2)}
    # The fair comparison: the same scans (those with a corrected pose), two pose sets.
    scans = [log.scans[k] for k in idx]
    same_est = _grid(scans, to_matrix4(compose(alignment, est)))
    same_ref = _grid(scans, ref.poses)
    identity = np.zeros(3)
    row["map"] = {**map_agreement(same_est, same_ref, identity, 1), **map_agreement(same_est, same_ref, identity, 2)}
    return row


def _front_end_alone(log) -> np.ndarray:
    """(N, 3) laser poses of the same SLAM without loop closures: what the closures add."""
    from slam.slam2d_config import Slam2dConfig
    from slam.slam2d_pipeline import run_slam2d

    return run_slam2d(log.scans, log.scan_laser_poses.poses, Slam2dConfig(loop_closure=False)).poses_xyt


def _grid(scans, T_world_laser: np.ndarray):
    from mapping.builder import MapBuilder
    from mapping.config import MappingConfig

    builder = MapBuilder(MappingConfig(), "map")
    for scan, T in zip(scans, T_world_laser):  # one bulk update per scan
        builder.add_laser_scan(scan, T)
    return builder.grid()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("ORCHARD_DATA", "../shared/data")))
    parser.add_argument("--logs", nargs="+", default=list(LOGS), choices=list(LOGS))
    parser.add_argument("--out", type=Path, default=Path("/tmp/orchard-slam2d-benchmark"))
    args = parser.parse_args()
    for name in args.logs:
        r = evaluate(name, args.data, args.out)
        s, o = r["slam"], r["odometry"]
        pub = PUBLISHED_M[name]
        print(f"\n== {name}: {r['duration_s']:.0f} s of data, {r['keyframes']} keyframes, closures "
              f"{r['loop_closures_accepted']} accepted / {r['loop_closures_rejected']} rejected, {r['relations']} relations")
        print(f"relation error, translation: SLAM {s['trans_mean_m']:.4f} +- {s['trans_std_m']:.4f} m "
              f"(published graph mapping {pub[0]:.3f} +- {pub[1]:.3f} m; ratio {s['trans_mean_m'] / pub[0]:.2f}); "
              f"odometry {o['trans_mean_m']:.4f} +- {o['trans_std_m']:.4f} m")
        fe = r["front_end"]
        print(f"without loop closures (front end alone): relation error {fe['trans_mean_m']:.4f} +- "
              f"{fe['trans_std_m']:.4f} m, ATE rmse {fe['ate_rmse_m']:.3f} m")
        print(f"relation error, rotation: SLAM {s['rot_mean_deg']:.3f} +- {s['rot_std_deg']:.3f} deg; "
              f"odometry {o['rot_mean_deg']:.3f} +- {o['rot_std_deg']:.3f} deg")
        f = r["floor"]
        print(f"reference floor: on {f['pairs']} well-overlapping relations pairwise ICP differs from the corrected "
              f"poses by {f['icp_vs_reference_m']:.4f} +- {f['icp_vs_reference_std_m']:.4f} m; SLAM from ICP by "
              f"{f['slam_vs_icp_m']:.4f} m")
        print(f"ATE (SE(2) aligned): SLAM rmse {s['ate_rmse_m']:.3f} m, max {s['ate_max_m']:.3f} m; "
              f"odometry rmse {o['ate_rmse_m']:.3f} m (ratio {o['ate_rmse_m'] / s['ate_rmse_m']:.0f}x)")
        for label, m in (("same scans", r["map"]), ("orchard-map outputs (all scans vs corrected ones)", r["map_outputs"])):
            print(f"map vs corrected-pose map, {label}: occupied within 1 cell P {m['precision_1cell']:.3f} "
                  f"R {m['recall_1cell']:.3f} F1 {m['f1_1cell']:.3f}; within 2 cells P {m['precision_2cell']:.3f} "
                  f"R {m['recall_2cell']:.3f} F1 {m['f1_2cell']:.3f}; IoU {m['iou']:.3f}")
        print(f"time: SLAM {r['slam_cpu_s']:.0f} s CPU, whole orchard-map {r['map_cpu_s']:.0f} s CPU "
              f"({r['map_wall_s']:.0f} s wall, shared machine) for {r['duration_s']:.0f} s of data: "
              f"{r['map_cpu_s'] / r['duration_s']:.3f} of real time")


if __name__ == "__main__":
    main()
