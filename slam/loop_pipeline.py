"""The back end of `orchard-map`: keyframes of one or more odometry runs, loop closure, the
optimised trajectories (interpolated between keyframes) that the grid is built from, and the files.

With loop closure the results folder holds `trajectory.tum` (the optimised poses the map was
built from), `trajectory_odometry.tum` (the odometry alone), `loop_closures.csv` and
`trajectory.png` (odometry, optimised, ground truth, closures); with several sessions
`trajectory_session<N>.tum` per session, all in the map frame (session 0's odometry frame).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datasets.records import Trajectory
from slam.loop_closure import LoopClosureConfig


@dataclass
class Session:
    """One recording: its bag, LiDAR topic, odometry trajectory (T_odom_base) and base frame."""

    bag: Path
    lidar: str
    trajectory: Trajectory
    base_frame: str
    ground_truth: Trajectory | None = None   # or a TUM path (read here)
    end_ns: int | None = None   # a run that a damaged bag stopped: its last pose's stamp (the bag is read up to it)

    def __post_init__(self):
        if self.ground_truth is not None and not isinstance(self.ground_truth, Trajectory):
            from datasets.trajectory_io import read_tum

            self.ground_truth = read_tum(self.ground_truth)


def should_close_loops(config: LoopClosureConfig, trajectories: list[Trajectory]) -> bool:
    """On when enabled and either several sessions are given or the run is long enough."""
    if not config.enabled:
        return False
    return len(trajectories) > 1 or trajectories[0].length_m >= config.min_run_length_m


def close_session_loops(sessions: list[Session], config: LoopClosureConfig, odometry_config, out: Path,
                        summary: dict) -> list[Trajectory]:
    """Loop-closed scan-rate trajectories (one per session, map frame); writes the files above."""
    from datasets.bags import BagReader
    from slam.keyframes import Keyframes, build_keyframes, lidar_extrinsic
    from slam.loop_closure import close_loops, corrected_trajectory

    t0, cpu0 = time.perf_counter(), time.process_time()
    parts = []
    for n, s in enumerate(sessions):
        with BagReader(s.bag) as reader:
            T_base_lidar = lidar_extrinsic(reader, s.lidar, s.base_frame, odometry_config)
        parts.append(build_keyframes(s.bag, s.lidar, s.trajectory, T_base_lidar, config.keyframes, session=n,
                                     end_ns=s.end_ns))
        parts[-1].frames = [str(s.bag)]
    kf = Keyframes.joined(parts)
    result = close_loops(kf, config)
    frame = sessions[0].trajectory.frame
    out_trajectories = []
    for n, s in enumerate(sessions):
        sel = kf.session == n
        out_trajectories.append(corrected_trajectory(s.trajectory, kf.stamps_ns[sel], kf.poses[sel],
                                                     result.poses[sel], frame))
    lc = dict(result.summary)
    lc["keyframe_memory_mb"] = sum(c.nbytes for c in kf.clouds) / 1e6
    lc["wall_s"], lc["cpu_s"] = time.perf_counter() - t0, time.process_time() - cpu0
    if any(s.ground_truth is not None for s in sessions):
        lc.update(accuracy_against_truth(sessions, out_trajectories, kf, result))
    summary["loop_closure"] = lc
    _write_files(out, sessions, out_trajectories, kf, result)
    return out_trajectories


def accuracy_against_truth(sessions, optimised, kf, result) -> dict:
    """ATE of the odometry and of the optimised trajectory per session, and the closures whose
    measured relative pose is off the truth (false closures: > 1 m or > 5 deg)."""
    from datasets.metrics import ate
    from slam.map_pipeline import poses_at

    out = {"ate_odometry_m": [], "ate_loop_closed_m": []}
    truth_kf = []
    for n, (s, opt) in enumerate(zip(sessions, optimised)):
        if s.ground_truth is None:
            out["ate_odometry_m"].append(None)
            out["ate_loop_closed_m"].append(None)
            truth_kf.append(None)
            continue
        out["ate_odometry_m"].append(ate(s.trajectory, s.ground_truth)["rmse_m"])
        out["ate_loop_closed_m"].append(ate(opt, s.ground_truth)["rmse_m"])
        _, T = poses_at(s.ground_truth, kf.stamps_ns[kf.session == n], int(1e8))
        truth_kf.append(T)
    index_in_session = np.concatenate([np.arange((kf.session == n).sum()) for n in range(len(sessions))])
    false = 0
    for r in result.closures:
        ti, tj = truth_kf[r["session_i"]], truth_kf[r["session_j"]]
        if ti is None or tj is None:
            continue
        T_true = np.linalg.inv(ti[index_in_session[r["i"]]]) @ tj[index_in_session[r["j"]]]
        E = np.linalg.inv(T_true) @ r["T_i_j"]
        angle = np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1) / 2, -1, 1)))
        r["true_error_m"] = float(np.linalg.norm(E[:3, 3]))
        r["true"] = bool(r["true_error_m"] <= 1.0 and angle <= 5.0)
        false += int(r["status"] == "accepted" and not r["true"])
    out["false_accepted"] = false
    return out


def _write_files(out: Path, sessions, trajectories, kf, result) -> None:
    from datasets.trajectory_io import write_tum
    from slam.loop_outputs import draw_closures, write_closures_csv

    write_closures_csv(out / "loop_closures.csv", result.closures)
    files = {"trajectory.tum": trajectories[0], "trajectory_odometry.tum": sessions[0].trajectory}
    if len(sessions) > 1:
        files.update({f"trajectory_session{n}.tum": t for n, t in enumerate(trajectories)})
    for name, trajectory in files.items():
        write_tum(out / name, trajectory)  # whole or not at all; a full disk names the file
    tracks = {}
    for n, (s, t) in enumerate(zip(sessions, trajectories)):
        tag = f" {n}" if len(sessions) > 1 else ""
        if s.ground_truth is not None:
            tracks[f"ground truth{tag}"] = _truth_in_map(t, s.ground_truth)
        tracks[f"odometry{tag}"] = (result.T_map_session[n][:2, :2] @ s.trajectory.positions_xyz[:, :2].T).T + \
            result.T_map_session[n][:2, 3]
        tracks[f"loop closed{tag}"] = t.positions_xyz[:, :2]
    draw_closures(out / "trajectory.png", tracks, result.poses[:, :2, 3], result.closures)


def _truth_in_map(est: Trajectory, truth: Trajectory) -> np.ndarray:
    """(N, 2) ground-truth positions brought onto the estimate's frame (the ATE's alignment)."""
    from datasets.metrics import matched_poses, rigid_alignment

    e, r, _ = matched_poses(est, truth)
    R, t = rigid_alignment(r, e)
    return (truth.positions_xyz @ R.T + t)[:, :2]
