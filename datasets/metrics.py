"""Trajectory error metrics: ATE (with Umeyama SE(3)/Sim(3) alignment), RPE, KITTI segment errors.

Conventions (`est` is the estimate, `ref` the reference; poses are `T_frame_body`):
- Poses are paired by time with `trajectory_io.associate` (one-to-one, nearest stamp within
  `max_dt_ns`).
- ATE: `ref ~ s R est + t` fitted on positions (Umeyama 1991), error = |p_ref - p_est'|; a run
  whose positions cannot fix that rotation (under 3 poses, or on one line) is aligned by its first pose.
- RPE: over pose pairs (i, j), E = (ref_i^-1 ref_j)^-1 (est_i^-1 est_j); translation error |t(E)|,
  rotation error = angle(E). Pairs come from the reference (distance travelled is measured on
  it, which does not drift).
- KITTI (devkit `evaluate_odometry.cpp`): from every `step_frames`-th frame i and each segment
  length L, j = the first frame whose travelled distance exceeds dist[i] + L; t_err = |t(E)| / L,
  r_err = angle(E) / L, averaged over all segments of all lengths.
Rotation angles are the norm of the rotation vector (accurate at small angles).

Against evo (tests/test_metrics.py): ATE and RPE agree to 1e-6 on the same pairs. Differences:
evo's association may pair one reference pose with several estimates (ours is one-to-one); evo's
RPE takes pairs from the estimate unless `pairs_from_reference=True`; with all_pairs and a
distance delta evo takes the pose whose distance is closest to delta within a tolerance, ours the
first that reaches it; evo has no KITTI segment metric (ours follows the devkit).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from datasets.errors import DatasetError
from datasets.records import Trajectory
from datasets.trajectory_io import associate
from datasets.transforms import invert
from datasets.wording import counted

KITTI_LENGTHS_M = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
DEFAULT_MAX_DT_NS = 10_000_000  # 10 ms, evo's default association window


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares similarity dst ~ s R src + t (Umeyama 1991).

    src, dst : (N, 3) corresponding points.  Returns R (3, 3), t (3,), s (1.0 without scale).
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 3)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 3)
    if src.shape != dst.shape:
        raise DatasetError(f"umeyama: {src.shape[0]} source points but {dst.shape[0]} destination points")
    mean_src, mean_dst = src.mean(axis=0), dst.mean(axis=0)
    src_c, dst_c = src - mean_src, dst - mean_dst
    n = src.shape[0]
    cov = dst_c.T @ src_c / max(n, 1)
    u, d, vt = np.linalg.svd(cov)
    if n < 2 or np.count_nonzero(d > np.finfo(np.float64).eps) < 2:
        raise DatasetError(f"umeyama: degenerate point set ({n} points, all on one point or line)")
    sign = np.eye(3)
    if np.linalg.det(u) * np.linalg.det(vt) < 0:
        sign[2, 2] = -1.0  # a rotation, not a reflection
    R = u @ sign @ vt
    var_src = (src_c ** 2).sum() / n
    s = float(np.trace(np.diag(d) @ sign) / var_src) if with_scale else 1.0
    t = mean_dst - s * R @ mean_src
    return R, t, s


def matched_poses(est: Trajectory, ref: Trajectory, max_dt_ns: int = DEFAULT_MAX_DT_NS):
    """Time-associated poses: (est_poses (K, 4, 4), ref_poses (K, 4, 4), stamps_ns (K,) of ref)."""
    idx_est, idx_ref = associate(est.stamps_ns, ref.stamps_ns, max_dt_ns)
    if idx_est.size == 0:
        raise DatasetError(
            f"no matching stamps between estimate ({counted(len(est), 'pose')}) and reference ({counted(len(ref), 'pose')}) "
            f"within {max_dt_ns * 1e-9:g} s")
    return est.poses[idx_est], ref.poses[idx_ref], ref.stamps_ns[idx_ref]


def _one_place(positions: np.ndarray) -> bool:
    """Whether (K, 3) positions leave Umeyama's rotation undetermined: fewer than 3, or all on one line."""
    if positions.shape[0] < 3:
        return True
    return np.count_nonzero(np.linalg.svd(positions - positions.mean(axis=0), compute_uv=False) >
                            np.finfo(np.float64).eps * positions.shape[0]) < 2


def _first_pose_transform(src_poses: np.ndarray, dst_poses: np.ndarray) -> np.ndarray | None:
    """dst[0] src[0]^-1 (4, 4) where the paired (K, 4, 4) positions cannot fix Umeyama's rotation
    (either side `_one_place`); None where they can."""
    if _one_place(src_poses[:, :3, 3]) or _one_place(dst_poses[:, :3, 3]):
        return dst_poses[0] @ invert(src_poses[0])
    return None


def rigid_alignment(src_poses: np.ndarray, dst_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """R (3, 3), t (3,) with dst ~ R src + t for paired (K, 4, 4) poses: Umeyama on the positions, or,
    for a run too short for it (as `align_poses`), the first poses' relative transform."""
    T = _first_pose_transform(src_poses, dst_poses)
    if T is not None:
        return T[:3, :3], T[:3, 3]
    R, t, _ = umeyama(src_poses[:, :3, 3], dst_poses[:, :3, 3], with_scale=False)
    return R, t


def align_poses(est_poses: np.ndarray, ref_poses: np.ndarray, align: str) -> tuple[np.ndarray, float]:
    """est (K, 4, 4) brought onto ref by `align` in {"se3", "sim3", "none"} -> (aligned (K, 4, 4), scale).

    A run too short for Umeyama (fewer than 3 poses, or positions on one line: one scan, a robot that
    never moved) is aligned by its first pose instead, scale 1."""
    if align not in ("se3", "sim3", "none"):
        raise DatasetError(f"unknown alignment '{align}' (expected se3, sim3 or none)")
    if align == "none":
        return est_poses.copy(), 1.0
    T = _first_pose_transform(est_poses, ref_poses)
    if T is not None:
        return T @ est_poses, 1.0
    R, t, s = umeyama(est_poses[:, :3, 3], ref_poses[:, :3, 3], with_scale=align == "sim3")
    out = est_poses.copy()
    out[:, :3, :3] = R @ est_poses[:, :3, :3]
    out[:, :3, 3] = s * est_poses[:, :3, 3] @ R.T + t
    return out, s


def _stats(errors: np.ndarray, prefix: str, unit: str) -> dict:
    return {
        f"{prefix}rmse_{unit}": float(np.sqrt(np.mean(errors ** 2))),
        f"{prefix}mean_{unit}": float(np.mean(errors)),
        f"{prefix}median_{unit}": float(np.median(errors)),
        f"{prefix}max_{unit}": float(np.max(errors)),
    }


def _angles_deg(R: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rotations -> (K,) rotation angles in degrees."""
    return np.degrees(Rotation.from_matrix(R).magnitude())


def ate_errors(est: Trajectory, ref: Trajectory, align: str = "se3", max_dt_ns: int = DEFAULT_MAX_DT_NS):
    """Per-pose errors after alignment: (stamps_ns (K,), trans_m (K,), rot_deg (K,), scale)."""
    est_poses, ref_poses, stamps_ns = matched_poses(est, ref, max_dt_ns)
    aligned, scale = align_poses(est_poses, ref_poses, align)
    trans_m = np.linalg.norm(ref_poses[:, :3, 3] - aligned[:, :3, 3], axis=1)
    rot_deg = _angles_deg(np.swapaxes(ref_poses[:, :3, :3], 1, 2) @ aligned[:, :3, :3])
    return stamps_ns, trans_m, rot_deg, scale


def ate(est: Trajectory, ref: Trajectory, align: str = "se3", max_dt_ns: int = DEFAULT_MAX_DT_NS) -> dict:
    """Absolute trajectory error of the positions after `align` ("se3", "sim3" or "none").

    Returns rmse_m, mean_m, median_m, max_m, rot_rmse_deg, scale (1.0 unless sim3), n (pairs).
    """
    _, trans_m, rot_deg, scale = ate_errors(est, ref, align, max_dt_ns)
    out = _stats(trans_m, "", "m")
    out["rot_rmse_deg"] = float(np.sqrt(np.mean(rot_deg ** 2)))
    out["scale"] = float(scale)
    out["n"] = int(trans_m.size)
    return out


def _relative(poses: np.ndarray, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(K, 4, 4) poses_i^-1 poses_j."""
    return invert(poses[i]) @ poses[j]


def _pairs_by_frames(n: int, delta: int, all_pairs: bool) -> tuple[np.ndarray, np.ndarray]:
    starts = np.arange(0, n - delta) if all_pairs else np.arange(0, n, delta)[:-1]
    return starts, starts + delta


def _pairs_by_distance(dist_m: np.ndarray, delta_m: float, all_pairs: bool) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (i, j) with j the first pose whose travelled distance from i reaches delta_m.

    all_pairs: from every pose; else consecutive, non-overlapping segments from pose 0.
    """
    ends = np.searchsorted(dist_m, dist_m + delta_m, side="left")
    if all_pairs:
        starts = np.flatnonzero(ends < dist_m.size)
        return starts, ends[starts]
    chain = [0]
    while ends[chain[-1]] < dist_m.size:  # one step per segment, not per pose
        chain.append(int(ends[chain[-1]]))
    chain = np.asarray(chain)
    return chain[:-1], chain[1:]


def travelled_m(poses: np.ndarray) -> np.ndarray:
    """(N,) distance travelled along the positions of (N, 4, 4) poses, 0 at the first."""
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def rpe(est: Trajectory, ref: Trajectory, delta: float = 1.0, unit: str = "m", all_pairs: bool = False,
        max_dt_ns: int = DEFAULT_MAX_DT_NS) -> dict:
    """Relative pose error over `delta` metres travelled (unit "m") or `delta` frames (unit "frames").

    all_pairs=False: consecutive segments (evo's default); True: a segment from every pose.
    Returns trans_rmse_m, trans_mean_m, trans_median_m, trans_max_m, rot_rmse_deg, rot_mean_deg,
    rot_max_deg, n (pairs).
    """
    est_poses, ref_poses, _ = matched_poses(est, ref, max_dt_ns)
    n = est_poses.shape[0]
    if unit == "frames":
        if int(delta) != delta or delta < 1:
            raise DatasetError(f"RPE: a frame delta must be a positive integer, got {delta}")
        i, j = _pairs_by_frames(n, int(delta), all_pairs)
    elif unit == "m":
        if not delta > 0:
            raise DatasetError(f"RPE: a distance delta must be positive, got {delta} m")
        i, j = _pairs_by_distance(travelled_m(ref_poses), float(delta), all_pairs)
    else:
        raise DatasetError(f"RPE: unknown delta unit '{unit}' (expected m or frames)")
    if i.size == 0:
        raise DatasetError(f"RPE: no pose pairs {delta} {unit} apart among {n} matched poses")
    E = invert(_relative(ref_poses, i, j)) @ _relative(est_poses, i, j)
    trans_m = np.linalg.norm(E[:, :3, 3], axis=1)
    rot_deg = _angles_deg(E[:, :3, :3])
    out = {**_stats(trans_m, "trans_", "m"), **_stats(rot_deg, "rot_", "deg")}
    del out["rot_median_deg"]
    out["n"] = int(i.size)
    return out


def kitti_segment_errors(est: Trajectory, ref: Trajectory, lengths_m=KITTI_LENGTHS_M, step_frames: int = 10,
                         max_dt_ns: int = DEFAULT_MAX_DT_NS) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    """Per segment length L: (t_err (K,) unitless m/m, r_err (K,) rad/m) of every segment found."""
    est_poses, ref_poses, _ = matched_poses(est, ref, max_dt_ns)
    dist = travelled_m(ref_poses)
    starts = np.arange(0, dist.size, step_frames)
    out = {}
    for length in lengths_m:  # the handful of segment lengths
        ends = np.searchsorted(dist, dist[starts] + length, side="right")
        ok = ends < dist.size
        i, j = starts[ok], ends[ok]
        E = invert(_relative(est_poses, i, j)) @ _relative(ref_poses, i, j)
        out[float(length)] = (np.linalg.norm(E[:, :3, 3], axis=1) / length,
                              Rotation.from_matrix(E[:, :3, :3]).magnitude() / length if i.size else np.zeros(0))
    return out


def kitti_errors(est: Trajectory, ref: Trajectory, lengths_m=KITTI_LENGTHS_M, step_frames: int = 10,
                 max_dt_ns: int = DEFAULT_MAX_DT_NS) -> dict:
    """KITTI odometry errors averaged over all segments of all `lengths_m`.

    Returns t_err_pct (%), r_err_deg_per_m, n_segments, and per length `by_length` {L: (t_err_pct,
    r_err_deg_per_m, n)}. Raises DatasetError when the run is shorter than every length.
    """
    per_length = kitti_segment_errors(est, ref, lengths_m, step_frames, max_dt_ns)
    t_all = np.concatenate([t for t, _ in per_length.values()])
    r_all = np.concatenate([r for _, r in per_length.values()])
    if t_all.size == 0:
        raise DatasetError(
            f"KITTI errors: the reference is {travelled_m(matched_poses(est, ref, max_dt_ns)[1])[-1]:.1f} m long, "
            f"shorter than every segment length ({min(lengths_m):g}..{max(lengths_m):g} m); pass shorter lengths_m")
    by_length = {
        length: (float(100 * t.mean()), float(np.degrees(r.mean())), int(t.size))
        for length, (t, r) in per_length.items() if t.size
    }
    return {
        "t_err_pct": float(100 * t_all.mean()),
        "r_err_deg_per_m": float(np.degrees(r_all.mean())),
        "n_segments": int(t_all.size),
        "by_length": by_length,
    }
