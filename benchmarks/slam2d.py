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
  corrected relation by this much; on relations across in-place turns, whose scans do not
  overlap, ICP bridged through the scan halfway through the turn does the same; the SLAM's
  relation is compared with the ICP one too, and with the corrected one on the relations ICP
  overlaps and on those it does not (within 10 s and revisits apart);
- the relation error split by the relation's rotation and by its length, and the minutes of the
  log whose relations add most to the mean (each relation counted at its first pose);
- how well each pose set, the corrected log's and the SLAM's, lays the reference scans on one
  another (`self_consistency`: point-to-line distance to the nearest endpoint of another pass and
  of the same pass): where the relations cannot be checked by pairwise ICP, which set the scans
  themselves side with;
- consecutive reference poses (about 1 m or 3 s apart) whose pairwise ICP is well conditioned
  (`consecutive_arbitration`): the SLAM's and the reference's distance from ICP there, and on the
  worst tenth of the SLAM's relations which of the two ICP sides with;
- with `--spread N`: the relation error of N more runs whose keyframe-edge floor is scaled by
  1.005, 1.010, ...: which closures a run accepts follows the estimate, so a change of a setting
  that moves the figure less than this spread has not been measured (Intel: 0.0365 at the
  default floor, 0.0370 at 1.005 times it);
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


def _icp(points_a, points_b, guess_xyt):
    """Pairwise point-to-line ICP of scan b onto scan a (0.3 m, then 0.1 m pairs) from a guess."""
    from slam.scan_refine2d import refine_pose, with_normals

    loose, submap = np.array([10.0, 10.0, 3.0]), with_normals(points_a)
    fit = refine_pose(submap, points_b, guess_xyt, guess_xyt, loose, max_distance_m=0.3, iterations=30)
    return refine_pose(submap, points_b, fit.pose_xyt, fit.pose_xyt, loose, max_distance_m=0.1, iterations=30)


def reference_floor(log, idx, ref_xyt, all_xyt, i, j, stamps_ns, samples: int = 600, seed: int = 0) -> dict:
    """How far the reference and the SLAM lie from what the scans say, on sampled relations:
    - well-overlapping ones (70 % of the points paired within 0.1 m): direct pairwise ICP;
    - relations within 10 s whose scans do not overlap (under 50 %: the in-place turns): bridged
      by ICP through the scan in between whose SLAM heading is halfway, when it overlaps both
      (60 %); the composed relation is what the scans say across the turn.
    Means of |ICP - reference| and |ICP - SLAM| (m). all_xyt : SLAM laser poses of every scan."""
    from slam.pose2d import between, compose, wrap_rad
    from slam.slam2d import scan_points
    from slam.slam2d_config import Slam2dConfig

    cfg, est_xyt = Slam2dConfig(), all_xyt[idx]
    t_s = (np.asarray(stamps_ns) - stamps_ns[0]) * 1e-9

    def points(k):
        s = log.scans[k]
        return scan_points(s.ranges_m, s.angles_rad, s.valid_mask(), cfg)

    pick = np.random.default_rng(seed).choice(len(i), min(samples, len(i)), replace=False)
    direct, bridged, split = [], [], []
    for a, b in zip(i[pick], j[pick]):  # one registration (or two) per sampled relation
        sa, sb = idx[a], idx[b]
        pa, pb = points(sa), points(sb)
        if len(pa) < 10 or len(pb) < 10:
            continue
        d, d_est = between(ref_xyt[a], ref_xyt[b]), between(est_xyt[a], est_xyt[b])
        fit = _icp(pa, pb, d)
        split.append((t_s[b] - t_s[a] > 10.0, fit.inlier_share >= 0.7, np.hypot(*between(d, d_est)[:2])))
        if fit.inlier_share >= 0.7:
            direct.append((np.hypot(*between(d, fit.pose_xyt)[:2]), np.hypot(*between(d_est, fit.pose_xyt)[:2])))
            continue
        if fit.inlier_share >= 0.5 or t_s[b] - t_s[a] > 10.0 or sb - sa < 2:
            continue
        mid = all_xyt[sa, 2] + 0.5 * wrap_rad(all_xyt[sb, 2] - all_xyt[sa, 2])
        c = sa + int(np.argmin(np.abs(wrap_rad(all_xyt[sa:sb + 1, 2] - mid))))
        pc = points(c)
        if len(pc) < 10:
            continue
        first = _icp(pa, pc, between(all_xyt[sa], all_xyt[c]))
        second = _icp(pc, pb, between(first.pose_xyt, d))
        if min(first.inlier_share, second.inlier_share) < 0.6:
            continue
        across = compose(first.pose_xyt, second.pose_xyt)
        bridged.append((np.hypot(*between(d, across)[:2]), np.hypot(*between(d_est, across)[:2])))
    direct, bridged = np.array(direct).reshape(-1, 2), np.array(bridged).reshape(-1, 2)
    revisit, overlapping, slam_vs_reference = np.array(split, float).reshape(-1, 3).T
    by_overlap = []  # SLAM vs reference where ICP checks the relation (overlapping) and where it cannot
    for kind, is_revisit in (("within 10 s", 1.0 - revisit), ("revisits", revisit)):
        for label, is_overlapping in (("overlapping", overlapping), ("not", 1.0 - overlapping)):
            m = (is_revisit * is_overlapping) > 0
            if m.any():
                by_overlap.append((kind, label, int(m.sum()), float(slam_vs_reference[m].mean())))
    return {"pairs": len(direct), "icp_vs_reference_m": float(direct[:, 0].mean()),
            "icp_vs_reference_std_m": float(direct[:, 0].std()), "slam_vs_icp_m": float(direct[:, 1].mean()),
            "icp_vs_reference_median_m": float(np.median(direct[:, 0])),
            "slam_vs_icp_median_m": float(np.median(direct[:, 1])), "turn_pairs": len(bridged),
            "turn_icp_vs_reference_m": float(bridged[:, 0].mean()) if len(bridged) else np.nan,
            "turn_slam_vs_icp_m": float(bridged[:, 1].mean()) if len(bridged) else np.nan, "by_overlap": by_overlap}


WELL_OVERLAPPING = 0.75     # share of a scan's points paired within 0.1 m by pairwise ICP
WELL_CONDITIONED = 2000.0   # smallest translational information of that ICP (1/m^2): sigma under 2.2 cm


def consecutive_arbitration(log, idx, ref_xyt, all_xyt) -> dict:
    """Pairwise ICP as the arbiter between the SLAM and the reference on consecutive reference
    poses (k, k + 1) whose ICP overlaps (`WELL_OVERLAPPING`) and is well conditioned
    (`WELL_CONDITIONED`; corridors and turns left out, where ICP itself slides). Means of
    |SLAM - reference|, |ICP - reference| and |ICP - SLAM| (m) over them and over the tenth where
    the SLAM differs most from the reference, and the share of that tenth where the SLAM lies
    nearer to ICP than the reference does."""
    from slam.pose2d import between
    from slam.slam2d import scan_points
    from slam.slam2d_config import Slam2dConfig

    cfg, est_xyt = Slam2dConfig(), all_xyt[idx]

    def points(k):
        s = log.scans[k]
        return scan_points(s.ranges_m, s.angles_rad, s.valid_mask(), cfg)

    rows = []
    for k in range(len(idx) - 1):  # one registration per consecutive pair
        pa, pb = points(idx[k]), points(idx[k + 1])
        if len(pa) < 10 or len(pb) < 10:
            continue
        d_ref, d_est = between(ref_xyt[k], ref_xyt[k + 1]), between(est_xyt[k], est_xyt[k + 1])
        fit = _icp(pa, pb, d_est)
        if fit.inlier_share < WELL_OVERLAPPING or np.linalg.eigvalsh(fit.information[:2, :2])[0] < WELL_CONDITIONED:
            continue
        rows.append([np.hypot(*between(d_ref, d_est)[:2]), np.hypot(*between(d_ref, fit.pose_xyt)[:2]),
                     np.hypot(*between(d_est, fit.pose_xyt)[:2])])
    e = np.array(rows).reshape(-1, 3)
    worst = e[e[:, 0] >= np.percentile(e[:, 0], 90)] if len(e) else e
    return {"pairs": len(e), "of": len(idx) - 1, "slam_vs_reference_m": float(e[:, 0].mean()),
            "icp_vs_reference_m": float(e[:, 1].mean()), "icp_vs_slam_m": float(e[:, 2].mean()),
            "worst_slam_vs_reference_m": float(worst[:, 0].mean()), "worst_icp_vs_reference_m": float(worst[:, 1].mean()),
            "worst_icp_vs_slam_m": float(worst[:, 2].mean()), "worst_slam_nearer": float((worst[:, 2] < worst[:, 1]).mean())}


PASS_GAP_S = 10.0           # scans further apart in time than this belong to different passes
CONSISTENCY_PAIR_M = 0.3    # an endpoint's partner lies within this of it
CONSISTENCY_CAP_M = 0.1     # a distance counts at most this much in the mean


def self_consistency(log, idx, xyt, stamps_ns, neighbours: int = 32, chunk: int = 100_000) -> dict:
    """How well poses (K, 3) of the reference scans `idx` lay those scans on one another: each
    endpoint's point-to-line distance to the nearest endpoint (within `CONSISTENCY_PAIR_M`) of
    another scan of another pass (more than `PASS_GAP_S` apart) and of the same pass, the line's
    normal fitted to its 8 nearest endpoints. Mean (each capped at `CONSISTENCY_CAP_M`), median
    and share under 2 cm, per kind: a pose set that puts the walls of two passes on one line
    scores lower, whichever set the relations are taken from."""
    from scipy.spatial import cKDTree

    from slam.pose2d import transform_points
    from slam.slam2d import scan_points
    from slam.slam2d_config import Slam2dConfig

    cfg = Slam2dConfig()
    local = [scan_points(log.scans[k].ranges_m, log.scans[k].angles_rad, log.scans[k].valid_mask(), cfg) for k in idx]
    label = np.repeat(np.arange(len(idx)), [len(p) for p in local])
    t_s = (np.asarray(stamps_ns) - stamps_ns[0]) * 1e-9
    world = np.vstack([transform_points(xyt[k], p) for k, p in enumerate(local)])  # one transform per scan
    tree = cKDTree(world)
    distances = {"other_pass": [], "same_pass": []}
    for lo in range(0, len(world), chunk):  # bounded memory: (chunk, neighbours) at a time
        w = world[lo:lo + chunk]
        d, q = tree.query(w, k=neighbours, distance_upper_bound=CONSISTENCY_PAIR_M)
        found = np.isfinite(d)
        q = np.where(found, q, 0)
        own = label[lo:lo + chunk, None]
        gap = np.abs(t_s[label[q]] - t_s[own])
        for kind, same in (("other_pass", False), ("same_pass", True)):
            ok = found & (label[q] != own) & ((gap <= PASS_GAP_S) == same)
            has = ok.any(axis=1)
            partner = q[np.arange(len(w)), np.argmax(ok, axis=1)][has]
            _, pnb = tree.query(world[partner], k=8)
            pc = world[pnb] - world[pnb].mean(axis=1, keepdims=True)
            pn = np.linalg.eigh(np.einsum("kni,knj->kij", pc, pc))[1][:, :, 0]
            distances[kind].append(np.abs(np.einsum("ki,ki->k", pn, w[has] - world[partner])))
    out = {}
    for kind, parts in distances.items():
        r = np.concatenate(parts)
        out[kind] = {"points": int(len(r)), "mean_m": float(np.minimum(r, CONSISTENCY_CAP_M).mean()),
                     "median_m": float(np.median(r)), "within_2cm": float((r < 0.02).mean())}
    return out


def _relation_errors(est_xyt, ref_xyt, i, j) -> tuple[np.ndarray, np.ndarray]:
    """(R,) translational error (m) of each relation (i, j), and (R, 3) the reference relations."""
    from slam.pose2d import between

    d_ref = between(ref_xyt[i], ref_xyt[j])
    return np.linalg.norm(between(d_ref, between(est_xyt[i], est_xyt[j]))[:, :2], axis=1), d_ref


def _binned(err: np.ndarray, value: np.ndarray, edges) -> list[tuple]:
    masks = [(lo, hi, (value >= lo) & (value < hi)) for lo, hi in zip(edges[:-1], edges[1:])]
    return [(lo, hi, int(m.sum()), float(err[m].mean())) for lo, hi, m in masks if m.any()]


def error_by_rotation(est_xyt, ref_xyt, i, j, edges_deg=(0, 45, 90, 135, 181)) -> list[tuple]:
    """(low, high, relations, mean translational error m) per bin of the relation's rotation."""
    err, d_ref = _relation_errors(est_xyt, ref_xyt, i, j)
    return _binned(err, np.degrees(np.abs(d_ref[:, 2])), edges_deg)


def error_by_length(est_xyt, ref_xyt, i, j, edges_m=(0.0, 0.5, 1.0, 2.0, 4.0, np.inf)) -> list[tuple]:
    """(low, high, relations, mean translational error m) per bin of the relation's length."""
    err, d_ref = _relation_errors(est_xyt, ref_xyt, i, j)
    return _binned(err, np.linalg.norm(d_ref[:, :2], axis=1), edges_m)


def worst_minutes(est_xyt, ref_xyt, i, j, stamps_ns, count: int = 5) -> list[tuple]:
    """(minute of the log, relations, mean translational error m) of the `count` minutes whose
    relations (counted at their first pose) add most to the mean error: where in the log it lies."""
    err, _ = _relation_errors(est_xyt, ref_xyt, i, j)
    minute = ((np.asarray(stamps_ns)[i] - stamps_ns[0]) // 60_000_000_000).astype(np.int64)
    rows = [(int(m), int((minute == m).sum()), float(err[minute == m].mean())) for m in np.unique(minute)]
    return sorted(rows, key=lambda r: -r[2] * r[1])[:count]


def evaluate(name: str, data: Path, out: Path, spread: int = 0) -> dict:
    from datasets.carmen import read_carmen
    from datasets.carmen_reference import reference_for_scans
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
    est_all = _laser_xyt(out / f"{name}-slam" / "trajectory.tum", log.T_base_laser)
    est = est_all[idx]
    odom = from_matrix(log.scan_laser_poses.poses)[idx]
    front = _front_end_alone(log)[idx]
    for label, xyt in (("slam", est), ("odometry", odom), ("front_end", front)):
        row[label] = {**trajectory_error(xyt, ref_xyt), **relation_error(xyt, ref_xyt, i, j)}

    row["by_rotation"] = error_by_rotation(est, ref_xyt, i, j)
    row["by_length"] = error_by_length(est, ref_xyt, i, j)
    row["worst_minutes"] = worst_minutes(est, ref_xyt, i, j, ref.stamps_ns)
    revisit = np.abs(ref.stamps_ns[j] - ref.stamps_ns[i]) > 10e9   # the pairs within 1 m, further apart in time
    row["by_kind"] = [(kind, int(m.sum()), relation_error(est, ref_xyt, i[m], j[m])["trans_mean_m"])
                      for kind, m in (("within 10 s", ~revisit), ("revisits", revisit)) if m.any()]
    row["floor"] = reference_floor(log, idx, ref_xyt, est_all, i, j, ref.stamps_ns, samples=3000)
    row["arbitration"] = consecutive_arbitration(log, idx, ref_xyt, est_all)
    row["consistency"] = {label: self_consistency(log, idx, xyt, ref.stamps_ns)
                          for label, xyt in (("corrected", ref_xyt), ("SLAM", est))}
    row["spread"] = perturbed_spread(log, idx, ref_xyt, i, j, spread)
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


def perturbed_spread(log, idx, ref_xyt, i, j, runs: int) -> list[float]:
    """Relation errors (m) of `runs` runs with the keyframe-edge floor 0.5 %, 1 %, ... larger."""
    from dataclasses import replace

    from slam.slam2d_config import Slam2dConfig
    from slam.slam2d_eval import relation_error
    from slam.slam2d_pipeline import run_slam2d

    base = Slam2dConfig()
    errors = []
    for k in range(1, runs + 1):  # a whole SLAM run each
        cfg = replace(base, edge_sigma_m=base.edge_sigma_m * (1.0 + 0.005 * k))
        poses = run_slam2d(log.scans, log.scan_laser_poses.poses, cfg).poses_xyt[idx]
        errors.append(relation_error(poses, ref_xyt, i, j)["trans_mean_m"])
    return errors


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


def _laid(consistency: dict, kind: str) -> str:
    c = consistency[kind]
    return f"mean {c['mean_m'] * 100:.2f} cm, median {c['median_m'] * 100:.2f} cm, {100 * c['within_2cm']:.1f} % within 2 cm"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=Path(os.environ.get("ORCHARD_DATA", "../shared/data")))
    parser.add_argument("--logs", nargs="+", default=list(LOGS), choices=list(LOGS))
    parser.add_argument("--out", type=Path, default=Path("/tmp/orchard-slam2d-benchmark"))
    parser.add_argument("--spread", type=int, default=0, metavar="N",
                        help="N more SLAM runs with the edge floor 0.5 %% larger each: the run-to-run spread")
    args = parser.parse_args()
    for name in args.logs:
        r = evaluate(name, args.data, args.out, args.spread)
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
        print("relation error by the relation's rotation: " + ", ".join(
            f"{lo}-{min(hi, 180)} deg {e:.4f} m ({n})" for lo, hi, n, e in r["by_rotation"]))
        print("relation error by the relation's length: " + ", ".join(
            f"{lo:g}-{hi:g} m {e:.4f} m ({n})" for lo, hi, n, e in r["by_length"]))
        print("minutes of the log whose relations add most error: " + ", ".join(
            f"minute {m} {e:.4f} m ({n})" for m, n, e in r["worst_minutes"]))
        if r["spread"]:
            runs = np.array([s["trans_mean_m"], *r["spread"]])
            print(f"run-to-run spread (edge floor x 1, 1.005, ...): relation error {runs.mean():.4f} +- {runs.std():.4f} m "
                  f"over {len(runs)} runs ({', '.join(f'{e:.4f}' for e in runs)})")
        print("relation error by kind: " + ", ".join(f"{kind} {e:.4f} m ({n})" for kind, n, e in r["by_kind"]))
        f = r["floor"]
        print(f"reference floor: on {f['pairs']} well-overlapping relations pairwise ICP differs from the corrected "
              f"poses by {f['icp_vs_reference_m']:.4f} +- {f['icp_vs_reference_std_m']:.4f} m; SLAM from ICP by "
              f"{f['slam_vs_icp_m']:.4f} m (medians {f['icp_vs_reference_median_m']:.4f} / {f['slam_vs_icp_median_m']:.4f} m); on {f['turn_pairs']} relations across turns (no overlap, bridged by ICP "
              f"through the scan halfway) the bridged ICP differs from the corrected poses by "
              f"{f['turn_icp_vs_reference_m']:.4f} m, from the SLAM by {f['turn_slam_vs_icp_m']:.4f} m")
        print("SLAM vs corrected poses on the sampled relations, by whether pairwise ICP overlaps them (70 %): " + ", ".join(
            f"{kind} {ov} {e:.4f} m ({n})" for kind, ov, n, e in f["by_overlap"]))
        a = r["arbitration"]
        print(f"consecutive reference poses, {a['pairs']} of {a['of']} with well-conditioned pairwise ICP: SLAM vs "
              f"reference {a['slam_vs_reference_m']:.4f} m, ICP vs reference {a['icp_vs_reference_m']:.4f} m, ICP vs SLAM "
              f"{a['icp_vs_slam_m']:.4f} m; on the worst tenth {a['worst_slam_vs_reference_m']:.4f} / "
              f"{a['worst_icp_vs_reference_m']:.4f} / {a['worst_icp_vs_slam_m']:.4f} m, the SLAM nearer to ICP than "
              f"the reference in {100 * a['worst_slam_nearer']:.0f} %")
        print("the reference scans laid on one another (point-to-line, capped at 0.1 m), another pass / the same "
              "pass: " + "; ".join(f"{label} poses {_laid(c, 'other_pass')} / {_laid(c, 'same_pass')}"
                                   for label, c in r["consistency"].items()))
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
