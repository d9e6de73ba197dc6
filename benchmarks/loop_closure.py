"""Loop closure on simulated orchards with repeated rows (`benchmarks/loop_closure_routes.py`).

Per seed: the odometry alone against the loop-closed trajectory (ATE, SE(3)-aligned), the
candidates of the two place-recognition sources scored against the simulator's truth (a
candidate is true when the two keyframes lie within 3 m), verified, accepted and false closures
(an accepted closure whose relative pose is more than 1 m or 5 deg off the truth), and CPU time
against the odometry's own (the peer in this script: wall time on a shared machine misleads).

Odometry drift is made visible two ways: (A) LiDAR-inertial odometry without wheel odometry with
a heading drift added (an uncompensated gyro bias, `--drift-deg-s`); (B, `--lidar-only`) LiDAR-only
odometry on a 12 m range cut (genuine drift along the rows). `--sessions`: a second session of
the same world driven the other way from the far corner, merged with the first into one map,
whose F1 against the ground-truth map is compared with the first session's alone.

usage: .venv/bin/python benchmarks/loop_closure.py --seeds 0,1,2 [--duration-s 240] [--lidar-only] [--sessions]
Targets: ATE loop closed <= 0.5x odometry; 0 accepted false closures; merged F1 within 0.02.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from loop_closure_routes import repeated_rows_run  # noqa: E402

TRUE_CANDIDATE_M = 3.0


def odometry(run: Path, lidar_only: bool):
    from slam.config import IcpConfig, OdometryConfig, ScanConfig
    from slam.pipeline import run_odometry

    if lidar_only:
        cfg = OdometryConfig(use_imu=False, use_wheel_odometry=False, scan=ScanConfig(max_range_m=12.0),
                             icp=IcpConfig())
    else:
        cfg = OdometryConfig(use_wheel_odometry=False)
    t0 = time.process_time()
    result = run_odometry(run / "bag", None, cfg)
    return result, time.process_time() - t0


def candidate_truth(kf, truth_poses: np.ndarray) -> dict:
    """Share of true candidates (truth distance <= 3 m) of each place-recognition source."""
    from slam.loop_closure import LoopClosureConfig
    from slam.place_recognition import descriptor_candidates, radius_candidates, rank_by_descriptor, scan_context

    pc = LoopClosureConfig().place
    descs = np.stack([scan_context(c, pc) for c in kf.clouds])
    truth_xy = truth_poses[:, :2, 3]
    out = {}
    radius = radius_candidates(kf.poses[:, :3, 3], kf.travelled_m, kf.session, pc)
    ranked, _, _ = rank_by_descriptor(radius, descs, pc, pc.max_descriptor_distance_within)
    descriptor = descriptor_candidates(descs, kf.travelled_m, kf.session, pc)
    desc_ranked, _, _ = rank_by_descriptor(descriptor, descs, pc, pc.max_descriptor_distance)
    # every pair truly within 3 m and far apart along the path: what a perfect source would find
    d_true = np.linalg.norm(truth_xy[:, None] - truth_xy[None, :], axis=2)
    gap = kf.travelled_m[:, None] - kf.travelled_m[None, :]
    possible = int(((d_true <= TRUE_CANDIDATE_M) & (gap >= pc.min_separation_m)).sum())
    for name, pairs in (("radius", radius), ("radius+descriptor", ranked), ("descriptor", descriptor),
                        ("descriptor ranked", desc_ranked)):
        true = np.linalg.norm(truth_xy[pairs[:, 0]] - truth_xy[pairs[:, 1]], axis=1) <= TRUE_CANDIDATE_M \
            if len(pairs) else np.zeros(0, bool)
        out[name] = (len(pairs), int(true.sum()))
    out["possible"] = possible
    return out


def one_case(run: Path, result, drift_radps: float, label: str, odometry_cpu_s: float) -> dict:
    from datasets.metrics import ate
    from datasets.trajectory_io import read_tum
    from slam.keyframes import build_keyframes, lidar_extrinsic
    from slam.loop_closure import LoopClosureConfig, close_loops, corrected_trajectory
    from slam.loop_pipeline import Session, accuracy_against_truth
    from slam.map_pipeline import poses_at
    from slam.odometry_drift import with_heading_drift
    from datasets.bags import BagReader
    from slam.config import OdometryConfig

    cfg = LoopClosureConfig()
    truth = read_tum(run / "ground_truth.tum")
    trajectory = with_heading_drift(result.trajectory, drift_radps) if drift_radps else result.trajectory
    lidar = result.topics["lidar"]
    t0 = time.process_time()
    with BagReader(run / "bag") as reader:
        T_base_lidar = lidar_extrinsic(reader, lidar, result.base_frame, OdometryConfig())
    kf = build_keyframes(run / "bag", lidar, trajectory, T_base_lidar, cfg.keyframes)
    t_kf = time.process_time() - t0
    lc = close_loops(kf, cfg)
    closed = corrected_trajectory(trajectory, kf.stamps_ns, kf.poses, lc.poses, trajectory.frame)
    cpu = time.process_time() - t0
    session = Session(run / "bag", lidar, trajectory, result.base_frame, truth)
    acc = accuracy_against_truth([session], [closed], kf, lc)
    _, truth_kf = poses_at(truth, kf.stamps_ns, int(1e8))
    cands = candidate_truth(kf, truth_kf)
    before, after = ate(trajectory, truth)["rmse_m"], ate(closed, truth)["rmse_m"]
    row = {"case": label, "length_m": trajectory.length_m, "keyframes": len(kf), "ate_odometry_m": before,
           "ate_closed_m": after, "ratio": after / before, "verified": lc.summary["verified"],
           "accepted": lc.summary["accepted"], "false_accepted": acc["false_accepted"],
           "candidates": cands, "cpu_s": cpu, "keyframes_cpu_s": t_kf, "odometry_cpu_s": odometry_cpu_s,
           "memory_mb": sum(c.nbytes for c in kf.clouds) / 1e6}
    return row


def print_row(seed: int, r: dict) -> None:
    c = r["candidates"]
    share = "  ".join(f"{k} {n}/{t} true" for k, (n, t) in ((k, v) for k, v in c.items() if k != "possible"))
    print(f"seed {seed} {r['case']:<24} {r['length_m']:6.0f} m  {r['keyframes']:4d} kf  ATE {r['ate_odometry_m']:.3f} -> "
          f"{r['ate_closed_m']:.3f} m ({r['ratio']:.2f}x)  closures {r['accepted']}/{r['verified']} accepted, "
          f"{r['false_accepted']} false  cpu {r['cpu_s']:.1f} s ({r['cpu_s'] / r['odometry_cpu_s']:.2f}x odometry's)  "
          f"{r['memory_mb']:.0f} MB", flush=True)
    print(f"        candidates: {share}  (true pairs possible: {c['possible']})", flush=True)


def sessions_case(seed: int, duration_s: float) -> dict:
    """F1 of the merged two-session map and of session a's alone, against the ground-truth map."""
    from datasets.map_io import load_map
    from datasets.metrics import matched_poses, umeyama
    from datasets.trajectory_io import read_tum
    from mapping.quality import compare_maps
    from slam.map_pipeline import MapPipelineConfig, build_map
    from slam.map_sessions import build_session_map

    run_a, run_b = repeated_rows_run(duration_s, seed, "a"), repeated_rows_run(duration_s, seed, "b")
    truth_map = load_map(run_a / "ground_truth_map.yaml")
    cfg = MapPipelineConfig()
    cfg.odometry.use_wheel_odometry = False
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, call in (("single", lambda o: build_map(run_a / "bag", o, cfg, ground_truth=run_a / "ground_truth.tum")),
                           ("merged", lambda o: build_session_map([run_a / "bag", run_b / "bag"], o, cfg,
                                                                  ground_truths=[run_a / "ground_truth.tum",
                                                                                 run_b / "ground_truth.tum"]))):
            o = Path(tmp) / name
            t0 = time.process_time()
            summary = call(o)
            est = read_tum(o / ("trajectory_session0.tum" if name == "merged" else "trajectory.tum"))
            e, r, _ = matched_poses(est, read_tum(run_a / "ground_truth.tum"))
            R, t, _ = umeyama(e[:, :3, 3], r[:, :3, 3], with_scale=False)
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = R, t
            q = compare_maps(load_map(o / "map_clean.yaml"), truth_map, 0.10, T_ref_est=T)
            lc = summary.get("loop_closure", {})
            out[name] = {"f1": q["f1"], "precision": q["precision"], "recall": q["recall"],
                         "cpu_s": time.process_time() - t0, "accepted": lc.get("accepted"),
                         "false_accepted": lc.get("false_accepted"), "ate_closed_m": lc.get("ate_loop_closed_m")}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--duration-s", type=float, default=240.0)
    ap.add_argument("--drift-deg-s", type=float, default=0.05)
    ap.add_argument("--lidar-only", action="store_true")
    ap.add_argument("--sessions", action="store_true")
    ap.add_argument("--no-drift-case", action="store_true", help="skip case A (added heading drift)")
    ap.add_argument("--no-reference", action="store_true", help="skip the LIO run without added drift")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    rows = []
    for seed in seeds:
        run = repeated_rows_run(args.duration_s, seed)
        if not args.no_drift_case:
            result, cpu = odometry(run, lidar_only=False)
            cases = [(np.radians(args.drift_deg_s), f"LIO + {args.drift_deg_s} deg/s")]
            cases = cases if args.no_reference else [(0.0, "LIO, no wheels")] + cases
            for drift, label in cases:
                rows.append(one_case(run, result, drift, label, cpu))
                print_row(seed, rows[-1])
        if args.lidar_only:
            result, cpu = odometry(run, lidar_only=True)
            rows.append(one_case(run, result, 0.0, "LiDAR-only, 12 m range", cpu))
            print_row(seed, rows[-1])
        if args.sessions:
            s = sessions_case(seed, args.duration_s)
            print(f"seed {seed} sessions: single F1 {s['single']['f1']:.4f} (ATE {s['single']['ate_closed_m']}), "
                  f"merged F1 {s['merged']['f1']:.4f} (ATE {s['merged']['ate_closed_m']}, "
                  f"{s['merged']['accepted']} closures, {s['merged']['false_accepted']} false), "
                  f"difference {s['merged']['f1'] - s['single']['f1']:+.4f} (target within 0.02); "
                  f"cpu {s['single']['cpu_s']:.0f} / {s['merged']['cpu_s']:.0f} s", flush=True)
    drifting = [r for r in rows if r["case"] != "LIO, no wheels"]
    if drifting:
        print(f"\n{len(seeds)} seeds ({args.seeds}), {args.duration_s:g} s runs: ATE ratio "
              f"{min(r['ratio'] for r in drifting):.2f}-{max(r['ratio'] for r in drifting):.2f}x (target <= 0.5x), "
              f"false closures accepted {sum(r['false_accepted'] for r in rows)} (target 0)")


if __name__ == "__main__":
    main()
