"""The files of an odometry run (DESIGN.md results folder)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.errors import OrchardError
from datasets.records import Trajectory

DIAGNOSTIC_COLUMNS = ("stamp_s", "mode", "points", "icp_iterations", "correspondences", "threshold_m", "correction_m",
                      "translation_ratio", "min_eigenvalue", "degenerate", "reset", "step_ms")


def write_csv(path: Path, header: list[str], rows: np.ndarray, fmt: str = "%.9g") -> None:
    np.savetxt(path, rows, delimiter=",", header=",".join(header), comments="", fmt=fmt)


def write_run_files(out: Path, result, ground_truth_xy: np.ndarray | None) -> None:
    """trajectory.tum/.kitti, trajectory_imu_rate.tum, biases.csv, diagnostics.csv, map.pcd, trajectory.png.

    ground_truth_xy : (M, 2) the ground truth in the odometry frame (`ground_truth_in_odom`), drawn in the picture.

    The map and the picture (binary writes and OpenCV, which release the GIL) go in a second thread
    while this one formats the text files."""
    from concurrent.futures import ThreadPoolExecutor

    out = Path(out)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="outputs") as pool:
        binary = pool.submit(_write_map_and_picture, out, result, ground_truth_xy)
        _write_text_files(out, result)
        binary.result()  # its error, if any, surfaces here


def _write_text_files(out: Path, result) -> None:
    from datasets.trajectory_io import write_kitti, write_tum

    write_tum(out / "trajectory.tum", result.trajectory)
    write_kitti(out / "trajectory.kitti", result.trajectory)
    if len(result.trajectory_imu_rate):
        write_tum_in_blocks(out / "trajectory_imu_rate.tum", result.trajectory_imu_rate)
    else:  # LiDAR-only: the scan-rate poses are all there is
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
    (out / "diagnostics.csv").write_text("\n".join(lines) + "\n")


def write_tum_in_blocks(path: Path, traj: Trajectory, block: int = 8192) -> None:
    """The file `datasets.trajectory_io.write_tum` writes, formatted `block` rows at a time: 30 minutes
    at IMU rate (378k rows) formatted at once took 790 MB of strings, in blocks 21 MB."""
    from datasets.trajectory_io import ns_to_seconds_text
    from datasets.transforms import to_xyz_quat_xyzw

    with open(path, "w") as f:
        f.write(f"# frame: {traj.body}\n# parent: {traj.frame}\n# timestamp tx ty tz qx qy qz qw\n")
        for i in range(0, len(traj), block):
            xyz, quat_xyzw = to_xyz_quat_xyzw(traj.poses[i:i + block])
            numbers = np.char.mod("%.9f", np.column_stack([xyz, quat_xyzw]))
            rows = np.column_stack([ns_to_seconds_text(traj.stamps_ns[i:i + block]), numbers])
            f.write("\n".join(" ".join(row) for row in rows.tolist()) + "\n")


def _write_map_and_picture(out: Path, result, ground_truth_xy: np.ndarray | None) -> None:
    from datasets.pcd import write_pcd
    from datasets.pictures import draw_top_view

    write_pcd(out / "map.pcd", result.map_points)
    tracks = {"odometry": result.trajectory.positions_xyz[:, :2]}
    if ground_truth_xy is not None:
        tracks = {"ground truth": ground_truth_xy, **tracks}
    pts = result.map_points
    if len(pts) > 200_000:
        pts = pts[:: len(pts) // 200_000 + 1]
    draw_top_view(out / "trajectory.png", tracks, points_xy=pts[:, :2])


def ground_truth_in_odom(est: Trajectory, ref: Trajectory, positions_xyz: np.ndarray | None = None) -> np.ndarray:
    """(N, 3) ground-truth positions (`positions_xyz`, default `ref`'s) brought onto the odometry
    frame by the ATE's SE(3) alignment of `ref` on `est`."""
    from datasets.metrics import matched_poses, rigid_alignment

    est_poses, ref_poses, _ = matched_poses(est, ref)
    R, t = rigid_alignment(ref_poses, est_poses)
    return (ref.positions_xyz if positions_xyz is None else positions_xyz) @ R.T + t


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
