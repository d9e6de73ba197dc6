"""The files and figures of a localisation run (DESIGN.md results folder of `orchard-localize`).

`LocalizationRun` holds one row per scan; `accuracy` scores it against ground truth;
`write_run_files` writes trajectory.tum, covariance.csv, map_to_odom.tum and localization.png.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datasets.records import OccupancyGrid, Trajectory

COVARIANCE_HEADER = "t,xx,xy,yy,yaw-yaw,particles,converged"


def se2_matrices(poses: np.ndarray) -> np.ndarray:
    """(N, 3) x, y, yaw -> (N, 4, 4)."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    T = np.tile(np.eye(4), (poses.shape[0], 1, 1))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 0, 3], T[:, 1, 3] = poses[:, 0], poses[:, 1]
    return T


def planar(T: np.ndarray) -> np.ndarray:
    """(..., 4, 4) -> (..., 3) x, y, yaw."""
    T = np.asarray(T, dtype=np.float64)
    return np.stack([T[..., 0, 3], T[..., 1, 3], np.arctan2(T[..., 1, 0], T[..., 0, 0])], axis=-1)


def wrap_rad(angle: np.ndarray) -> np.ndarray:
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass
class LocalizationRun:
    """One row per scan. stamps_ns (N,); poses (N, 3) base_link in the map; covariances (N, 3, 3);
    map_to_odom (N, 3); odom_poses (N, 3); particles (N,); updated, converged, lost (N,) bool;
    step_ms (N,) time of each filter call; snapshots: (stamp_ns, particles (M, 3)) drawn in the picture."""

    stamps_ns: list = field(default_factory=list)
    poses: list = field(default_factory=list)
    covariances: list = field(default_factory=list)
    map_to_odom: list = field(default_factory=list)
    odom_poses: list = field(default_factory=list)
    particles: list = field(default_factory=list)
    updated: list = field(default_factory=list)
    converged: list = field(default_factory=list)
    lost: list = field(default_factory=list)
    step_ms: list = field(default_factory=list)
    snapshots: list = field(default_factory=list)

    flush_due = False  # held whole in memory: nothing to write between scans (live_outputs.StreamingRun does)

    def add(self, estimate, odom_pose: np.ndarray, step_ms: float) -> None:
        self.stamps_ns.append(int(estimate.stamp_ns))
        self.poses.append(np.asarray(estimate.pose, dtype=np.float64))
        self.covariances.append(np.asarray(estimate.covariance, dtype=np.float64))
        self.map_to_odom.append(np.asarray(estimate.map_to_odom, dtype=np.float64))
        self.odom_poses.append(np.asarray(odom_pose, dtype=np.float64))
        self.particles.append(int(estimate.n_particles))
        self.updated.append(bool(estimate.updated))
        self.converged.append(bool(estimate.converged))
        self.lost.append(bool(estimate.lost))
        self.step_ms.append(float(step_ms))

    def arrays(self) -> dict:
        n = len(self.stamps_ns)
        return {
            "stamps_ns": np.asarray(self.stamps_ns, np.int64), "poses": np.asarray(self.poses).reshape(n, 3),
            "covariances": np.asarray(self.covariances).reshape(n, 3, 3),
            "map_to_odom": np.asarray(self.map_to_odom).reshape(n, 3),
            "odom_poses": np.asarray(self.odom_poses).reshape(n, 3),
            "particles": np.asarray(self.particles, np.int64), "updated": np.asarray(self.updated, bool),
            "converged": np.asarray(self.converged, bool), "lost": np.asarray(self.lost, bool),
            "step_ms": np.asarray(self.step_ms, np.float64),
        }

    def trajectory(self, frame: str) -> Trajectory:
        a = self.arrays()
        return Trajectory(a["stamps_ns"], se2_matrices(a["poses"]), frame, "base_link")


def driving_seconds(stamps_ns: np.ndarray, odom_poses: np.ndarray, min_speed_mps: float = 0.05) -> np.ndarray:
    """(N,) cumulative seconds spent moving faster than `min_speed_mps` by odometry, from the first scan."""
    dt = np.diff(stamps_ns) * 1e-9
    step = np.hypot(*np.diff(odom_poses[:, :2], axis=0).T)
    turn = np.abs(wrap_rad(np.diff(odom_poses[:, 2])))
    with np.errstate(invalid="ignore", divide="ignore"):
        moving = (step / dt > min_speed_mps) | (turn / dt > 0.05)
    return np.concatenate([[0.0], np.cumsum(np.where(moving & (dt > 0), dt, 0.0))])


def first_converged(converged: np.ndarray, stamps_ns: np.ndarray, restarted_ns: int | None) -> np.ndarray:
    """Indices of the converged scans that count: those at or after the filter's last restart at a
    better place (`restarted_ns`; None: every one), since a convergence before it was the wrong place's."""
    counts = converged if restarted_ns is None else converged & (stamps_ns >= restarted_ns)
    return np.flatnonzero(counts)


def summary_figures(run: LocalizationRun, restarted_ns: int | None = None) -> dict:
    """Updates, time per update, particles, time to convergence (the filter's own verdict, counted
    from its last restart at a better place, `restarted_ns`, when there was one)."""
    a = run.arrays()
    n = a["stamps_ns"].shape[0]
    out = {"scans": n}
    if n == 0:
        return out
    t_s = (a["stamps_ns"] - a["stamps_ns"][0]) * 1e-9
    update_ms = a["step_ms"][a["updated"]]
    out.update({
        "updates": int(a["updated"].sum()),
        "update_ms_mean": float(update_ms.mean()) if update_ms.size else None,
        "update_ms_max": float(update_ms.max()) if update_ms.size else None,
        "step_ms_mean": float(a["step_ms"].mean()),
        "particles_final": int(a["particles"][-1]), "particles_mean": float(a["particles"].mean()),
        "particles_max": int(a["particles"].max()),
        "duration_s": float(t_s[-1]),
        "lost_scans": int(a["lost"].sum()),
        "converged_at_end": bool(a["converged"][-1]),
    })
    hit = first_converged(a["converged"], a["stamps_ns"], restarted_ns)
    out["converged_after_s"] = float(t_s[hit[0]]) if hit.size else None
    out["converged_after_driving_s"] = float(driving_seconds(a["stamps_ns"], a["odom_poses"])[hit[0]]) if hit.size else None
    out.update(lost_at_end_figures(a["lost"], t_s))
    return out


def lost_at_end_figures(lost: np.ndarray, t_s: np.ndarray) -> dict:
    """The run of lost scans (N,) bool at the end: how many, and from when (seconds after the first
    scan, t_s (N,)); the last poses of such a run are the filter's guesses, not a localisation."""
    kept = np.flatnonzero(~lost)
    first_lost = int(kept[-1]) + 1 if kept.size else 0
    count = int(lost.shape[0] - first_lost)
    return {"lost_at_end_scans": count, "lost_at_end_from_s": float(t_s[first_lost]) if count else None}


def errors_against(run: LocalizationRun, reference: Trajectory, max_gap_ns: int = 10_000_000):
    """Per-scan errors against a reference of base_link: (idx (K,), position_m (K,), yaw_rad (K,))."""
    from slam.odometry_history import OdometryHistory

    a = run.arrays()
    track = OdometryHistory.of(reference, "reference", max_gap_ns)
    idx = np.flatnonzero(track.covers(a["stamps_ns"]))
    ref = planar(track.poses_at(a["stamps_ns"][idx]))
    est = a["poses"][idx]
    return idx, np.hypot(*(est[:, :2] - ref[:, :2]).T), wrap_rad(est[:, 2] - ref[:, 2])


def accuracy(run: LocalizationRun, reference: Trajectory, converged_error_m: float,
             max_gap_ns: int = 10_000_000, restarted_ns: int | None = None) -> dict:
    """Position/yaw RMSE and max after convergence (the filter's first `converged`, from its last
    restart at a better place, `restarted_ns`, when there was one), and when the
    estimate came within `converged_error_m` of the reference to stay. Scans further than
    `max_gap_ns` from a reference pose are not scored."""
    a = run.arrays()
    idx, pos_m, yaw_rad = errors_against(run, reference, max_gap_ns)
    if idx.size == 0:
        return {"matched": 0}
    t_s = (a["stamps_ns"] - a["stamps_ns"][0]) * 1e-9
    drive_s = driving_seconds(a["stamps_ns"], a["odom_poses"])
    out = {"matched": int(idx.size)}
    hit = first_converged(a["converged"][idx], a["stamps_ns"][idx], restarted_ns)
    after = slice(hit[0], None) if hit.size else slice(0, 0)

    def stats(sel, suffix):
        p, y = pos_m[sel], np.degrees(np.abs(yaw_rad[sel]))
        if p.size == 0:
            return {f"position_rmse{suffix}_m": None, f"position_max{suffix}_m": None,
                    f"yaw_rmse{suffix}_deg": None, f"yaw_max{suffix}_deg": None}
        return {f"position_rmse{suffix}_m": float(np.sqrt(np.mean(p ** 2))), f"position_max{suffix}_m": float(p.max()),
                f"yaw_rmse{suffix}_deg": float(np.sqrt(np.mean(y ** 2))), f"yaw_max{suffix}_deg": float(y.max())}

    out.update(stats(after, ""))
    out.update(stats(slice(None), "_all"))
    # Within the bound from some scan on, to the end.
    bad = np.flatnonzero(pos_m >= converged_error_m)
    first_good = 0 if bad.size == 0 else bad[-1] + 1
    if first_good < idx.size:
        out["within_bound_after_s"] = float(t_s[idx[first_good]])
        out["within_bound_after_driving_s"] = float(drive_s[idx[first_good]])
        out.update(stats(slice(first_good, None), "_within_bound"))
    else:
        out["within_bound_after_s"] = None
        out["within_bound_after_driving_s"] = None
    return out


def write_run_files(out: Path, run: LocalizationRun, grid: OccupancyGrid, reference: Trajectory | None) -> None:
    """trajectory.tum, covariance.csv, map_to_odom.tum, localization.png."""
    from datasets.cli_common import write_text_whole
    from datasets.trajectory_io import ns_to_seconds_text, write_tum

    a = run.arrays()
    for name, trajectory in (("trajectory.tum", run.trajectory(grid.frame)),
                             ("map_to_odom.tum", Trajectory(a["stamps_ns"], se2_matrices(a["map_to_odom"]),
                                                            grid.frame, "odom"))):
        write_tum(out / name, trajectory)
    cov = a["covariances"]
    numbers = np.char.mod("%.9g", np.column_stack([cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1], cov[:, 2, 2]]))
    rows = np.column_stack([ns_to_seconds_text(a["stamps_ns"]), numbers, a["particles"].astype(str),
                            a["converged"].astype(np.int64).astype(str)])
    lines = [COVARIANCE_HEADER] + [",".join(r) for r in rows.tolist()]
    write_text_whole(out / "covariance.csv", "\n".join(lines) + "\n")
    draw_localization(out / "localization.png", run, grid, reference)


def draw_localization(path: Path, run: LocalizationRun, grid: OccupancyGrid, reference: Trajectory | None) -> None:
    """The map with the estimate (and the reference) on top; below, the particles at a few instants."""
    import cv2

    from datasets.pictures import draw_top_view, side_by_side, write_image

    a = run.arrays()
    path = Path(path)
    stamps = a["stamps_ns"]
    ref_t = reference.stamps_ns if reference is not None else np.zeros(0, np.int64)
    ref_xy = reference.positions_xyz[:, :2] if reference is not None else np.zeros((0, 2))

    def tracks_until(stamp_ns: int) -> dict:
        """Reference and estimate from the first scan up to `stamp_ns`."""
        out = {}
        if reference is not None:
            out["ground truth"] = ref_xy[(ref_t >= stamps[0]) & (ref_t <= stamp_ns)]
        out["estimate"] = a["poses"][stamps <= stamp_ns, :2]
        return out

    tracks = tracks_until(int(stamps[-1])) if stamps.size else {"estimate": np.zeros((0, 2))}
    main = draw_top_view(None, tracks, grid=grid, max_side_px=1400)
    panels, titles = [], []
    t0 = stamps[0] if stamps.size else 0
    for stamp_ns, particles in run.snapshots:
        panels.append(draw_top_view(None, tracks_until(stamp_ns), points_xy=particles[:, :2], grid=grid,
                                    max_side_px=700, point_bgr=(40, 40, 220), point_radius_px=1))
        titles.append(f"particles at {(stamp_ns - t0) * 1e-9:.1f} s")
    rows = [main]
    for i in range(0, len(panels), 2):  # two snapshots a row, each half the main view's width
        row = side_by_side(None, panels[i:i + 2], titles[i:i + 2], height_px=panels[0].shape[0])
        width = main.shape[1] if i + 2 <= len(panels) else main.shape[1] // 2
        row = cv2.resize(row, (width, max(1, int(round(row.shape[0] * width / row.shape[1])))),
                         interpolation=cv2.INTER_AREA)
        rows.append(np.pad(row, ((0, 0), (0, main.shape[1] - width), (0, 0)), constant_values=255))
    write_image(path, np.vstack(rows))
