"""The files of an odometry run (DESIGN.md results folder)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.atomic_write import written_atomically
from datasets.errors import OrchardError
from datasets.records import Trajectory

DIAGNOSTIC_COLUMNS = ("stamp_s", "mode", "points", "icp_iterations", "correspondences", "threshold_m", "correction_m",
                      "translation_ratio", "min_eigenvalue", "degenerate", "reset", "step_ms")


def write_csv(path: Path, header: list[str], rows: np.ndarray, fmt: str = "%.9g") -> None:
    with written_atomically(path) as tmp:
        np.savetxt(tmp, rows, delimiter=",", header=",".join(header), comments="", fmt=fmt)


def write_trajectory_files(out: Path, result) -> None:
    """trajectory.tum/.kitti, trajectory_imu_rate.tum, biases.csv and diagnostics.csv of an
    `OdometryResult`, one after the other, each formatted in blocks and written whole or not at all;
    the IMU-rate poses are composed block by block as they are written, never all at once (at 200 Hz
    92 MB an hour)."""
    from datasets.trajectory_io import write_kitti, write_tum, write_tum_blocks

    write_tum(out / "trajectory.tum", result.trajectory)  # each whole or not at all
    write_kitti(out / "trajectory.kitti", result.trajectory)
    imu_rate = result.imu_rate
    if len(imu_rate):
        write_tum_blocks(out / "trajectory_imu_rate.tum", imu_rate.blocks(), imu_rate.frame, imu_rate.body)
    else:  # LiDAR-only: the scan rate
        write_tum(out / "trajectory_imu_rate.tum", result.trajectory)
    b = result.biases
    write_csv(out / "biases.csv", ["stamp_s", "gyro_x_radps", "gyro_y_radps", "gyro_z_radps",
                                   "accel_x_mps2", "accel_y_mps2", "accel_z_mps2"],
              np.column_stack([b["stamp_ns"] * 1e-9, b["gyro_radps"], b["accel_mps2"]]), fmt="%.9f")
    d = result.diagnostics
    numbers = np.column_stack([d[c] for c in DIAGNOSTIC_COLUMNS[2:]]).reshape(len(d["mode"]), -1)
    lines = [",".join(DIAGNOSTIC_COLUMNS)]
    lines += [f"{t:.9f},{m}," + ",".join(f"{v:.6g}" for v in row)
              for t, m, row in zip(d["stamp_s"], d["mode"], numbers)]
    with written_atomically(out / "diagnostics.csv") as tmp:
        tmp.write_text("\n".join(lines) + "\n")


def write_map_and_picture(out: Path, trajectory: Trajectory, map_points: np.ndarray,
                          ground_truth_xy: np.ndarray | None) -> None:
    """map.pcd and trajectory.png: the (M, 3) map and the scan-rate `trajectory` (odometry frame),
    with `ground_truth_xy` (K, 2) (`ground_truth_in_odom`) drawn beside it. Needs no IMU-rate poses,
    so a run writes these before it assembles them (the picture's pixel arrays scale with K)."""
    from datasets.pcd import write_pcd
    from datasets.pictures import draw_top_view

    write_pcd(out / "map.pcd", map_points)
    tracks = {"odometry": trajectory.positions_xyz[:, :2]}
    if ground_truth_xy is not None:
        tracks = {"ground truth": ground_truth_xy, **tracks}
    pts = map_points
    if len(pts) > 200_000:
        pts = pts[:: len(pts) // 200_000 + 1]
    draw_top_view(out / "trajectory.png", tracks, points_xy=pts[:, :2])  # written whole by datasets.pictures


def _onto_odom(est: Trajectory, ref: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(R (3, 3), t (3,)): the ATE's SE(3) alignment of `ref` on `est`."""
    from datasets.metrics import matched_poses, rigid_alignment

    est_poses, ref_poses, _ = matched_poses(est, ref)
    return rigid_alignment(ref_poses, est_poses)


def ground_truth_in_odom(est: Trajectory, ref: Trajectory, positions_xyz: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) ground-truth positions (`positions_xyz`, default `ref`'s) brought onto the odometry
    frame by the ATE's SE(3) alignment of `ref` on `est`."""
    R, t = _onto_odom(est, ref)
    aligned = (ref.positions_xyz if positions_xyz is None else positions_xyz) @ R.T
    aligned += t  # in place: at 200 Hz an hour of positions is 17 MB a copy
    return aligned


def ground_truth_xy_in_odom(est: Trajectory, ref: Trajectory, positions_xyz: np.ndarray,
                            block: int = 16384) -> np.ndarray:
    """(N, 2) xy of `ground_truth_in_odom`, to the bit, aligned block by block into the result: no
    (N, 3) temporary (at 200 Hz an hour of positions is 17 MB)."""
    R, t = _onto_odom(est, ref)
    xy = np.empty((len(positions_xyz), 2))
    for start in range(0, len(positions_xyz), block):
        aligned = positions_xyz[start:start + block] @ R.T
        np.add(aligned[:, :2], t[:2], out=xy[start:start + block])
    return xy


def accuracy(est: Trajectory, ref: Trajectory) -> dict:
    """ATE (SE(3)-aligned), RPE per metre and per frame, and KITTI errors over lengths the run allows."""
    from datasets.metrics import ate, kitti_errors, rpe

    out = {"ate": ate(est, ref, align="se3")}
    for name, delta, unit in (("rpe_1m", 1.0, "m"), ("rpe_frame", 1, "frames")):
        try:
            out[name] = rpe(est, ref, delta=delta, unit=unit)
        except OrchardError as exc:  # too short a run for this delta
            out[name] = {"error": str(exc)}
    length = est.length_m
    lengths = tuple(L for L in (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0) if L < length) or \
        tuple(L for L in (length / 4, length / 2) if L > 1.0)
    if lengths:
        try:
            out["kitti"] = kitti_errors(est, ref, lengths_m=lengths)
        except OrchardError as exc:
            out["kitti"] = {"error": str(exc)}
    return out
