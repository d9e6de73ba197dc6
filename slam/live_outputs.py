"""The results of a live run written as it goes, so that memory stays flat over a day of scans.

`trajectory.tum`, `map_to_odom.tum` and `covariance.csv` (the offline command's files and formats)
receive their rows every `flush_rows` scans; the figures of `summary_figures` are kept as running
totals. Only an evaluation against ground truth reads the files back (`full_run`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datasets.trajectory_io import ns_to_seconds_text
from datasets.transforms import to_xyz_quat_xyzw
from slam.localize_outputs import COVARIANCE_HEADER, LocalizationRun, driving_seconds, first_converged, planar, se2_matrices

FLUSH_AT_LATEST = 4
_TUM_HEADER = "# frame: {body}\n# parent: {parent}\n# timestamp tx ty tz qx qy qz qw\n"


def _tum_lines(stamps_ns: np.ndarray, poses_xyyaw: np.ndarray) -> str:
    xyz, quat_xyzw = to_xyz_quat_xyzw(se2_matrices(poses_xyyaw))
    numbers = np.char.mod("%.9f", np.column_stack([xyz, quat_xyzw]))
    rows = np.column_stack([ns_to_seconds_text(stamps_ns), numbers])
    return "".join(" ".join(row) + "\n" for row in rows.tolist())


class StreamingRun:
    """Rows of a live run: `add` per scan, `flush` once `flush_due` (the caller picks a moment
    between scans: formatting 100 rows takes ~10 ms), `close` at the end. Rows never wait beyond
    FLUSH_AT_LATEST x flush_rows, so memory stays bounded however busy the caller is."""

    def __init__(self, out: Path, frame: str, flush_rows: int = 100):
        self.out = Path(out)
        self.frame = frame
        self.flush_rows = flush_rows
        self._chunk = LocalizationRun()
        self._files = {
            "trajectory": open(self.out / "trajectory.tum", "w"),
            "map_to_odom": open(self.out / "map_to_odom.tum", "w"),
            "covariance": open(self.out / "covariance.csv", "w"),
        }
        self._files["trajectory"].write(_TUM_HEADER.format(body="base_link", parent=frame))
        self._files["map_to_odom"].write(_TUM_HEADER.format(body="odom", parent=frame))
        self._files["covariance"].write(COVARIANCE_HEADER + "\n")
        self.count = 0
        self._totals = {"updates": 0, "update_ms_sum": 0.0, "update_ms_max": None, "step_ms_sum": 0.0,
                        "particles_sum": 0, "particles_max": 0, "lost": 0}
        self._first_ns = self._last_ns = None
        self._last_particles, self._last_converged = 0, False
        self._converged_at: tuple[float, float] | None = None   # (s, driving s) of the first converged scan
        self.restarted_ns: int | None = None                     # the filter's last restart at a better place
        self._drive_s, self._previous = 0.0, None               # driving seconds so far, last (stamp, odom)
        self._lost_tail, self._lost_from_ns = 0, None            # the lost scans at the end so far, from when

    def add(self, estimate, odom_pose: np.ndarray, step_ms: float) -> None:
        self._chunk.add(estimate, odom_pose, step_ms)
        self.count += 1
        if len(self._chunk.stamps_ns) >= FLUSH_AT_LATEST * self.flush_rows:
            self.flush()

    @property
    def flush_due(self) -> bool:
        """flush_rows rows wait to be written."""
        return len(self._chunk.stamps_ns) >= self.flush_rows

    def flush(self) -> None:
        if not self._chunk.stamps_ns:
            return
        a = self._chunk.arrays()
        self._files["trajectory"].write(_tum_lines(a["stamps_ns"], a["poses"]))
        self._files["map_to_odom"].write(_tum_lines(a["stamps_ns"], a["map_to_odom"]))
        cov = a["covariances"]
        numbers = np.char.mod("%.9g", np.column_stack([cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1], cov[:, 2, 2]]))
        rows = np.column_stack([ns_to_seconds_text(a["stamps_ns"]), numbers, a["particles"].astype(str),
                                a["converged"].astype(np.int64).astype(str)])
        self._files["covariance"].write("".join(",".join(r) + "\n" for r in rows.tolist()))
        for f in self._files.values():
            f.flush()
        self._accumulate(a)
        self._chunk = LocalizationRun()

    def _accumulate(self, a: dict) -> None:
        t = self._totals
        update_ms = a["step_ms"][a["updated"]]
        t["updates"] += int(a["updated"].sum())
        t["update_ms_sum"] += float(update_ms.sum())
        if update_ms.size:
            t["update_ms_max"] = max(t["update_ms_max"] or 0.0, float(update_ms.max()))
        t["step_ms_sum"] += float(a["step_ms"].sum())
        t["particles_sum"] += int(a["particles"].sum())
        t["particles_max"] = max(t["particles_max"], int(a["particles"].max()))
        t["lost"] += int(a["lost"].sum())
        self._track_lost_tail(a["lost"], a["stamps_ns"])
        stamps, odom = a["stamps_ns"], a["odom_poses"]
        if self._previous is not None:  # continue the driving time across chunks
            stamps, odom = np.r_[self._previous[0], stamps], np.vstack([self._previous[1], odom])
        drive = self._drive_s + driving_seconds(stamps, odom)
        if self._previous is not None:
            drive = drive[1:]
        if self._first_ns is None:
            self._first_ns = int(a["stamps_ns"][0])
        hit = first_converged(a["converged"], a["stamps_ns"], self.restarted_ns)
        if self._converged_at is None and hit.size:
            self._converged_at = ((int(a["stamps_ns"][hit[0]]) - self._first_ns) * 1e-9, float(drive[hit[0]]))
        self._drive_s = float(drive[-1])
        self._previous = (int(a["stamps_ns"][-1]), a["odom_poses"][-1])
        self._last_ns = int(a["stamps_ns"][-1])
        self._last_particles, self._last_converged = int(a["particles"][-1]), bool(a["converged"][-1])

    def _track_lost_tail(self, lost: np.ndarray, stamps_ns: np.ndarray) -> None:
        """The run of lost scans at the end, across chunks (a chunk with one scan kept starts it again)."""
        kept = np.flatnonzero(~lost)
        if kept.size:
            self._lost_tail, self._lost_from_ns = 0, None
            lost, stamps_ns = lost[kept[-1] + 1:], stamps_ns[kept[-1] + 1:]
        if lost.size:
            self._lost_from_ns = self._lost_from_ns if self._lost_tail else int(stamps_ns[0])
            self._lost_tail += int(lost.size)

    def restart(self, stamp_ns: int) -> None:
        """The filter restarted at a better place at `stamp_ns`: convergence counts from there."""
        self.restarted_ns, self._converged_at = int(stamp_ns), None

    def close(self) -> None:
        self.flush()
        for f in self._files.values():
            f.close()

    def figures(self) -> dict:
        """The figures `slam.localize_outputs.summary_figures` gives for the whole run."""
        self.flush()
        n, t = self.count, self._totals
        out = {"scans": n}
        if n == 0:
            return out
        out.update({
            "updates": t["updates"],
            "update_ms_mean": t["update_ms_sum"] / t["updates"] if t["updates"] else None,
            "update_ms_max": t["update_ms_max"], "step_ms_mean": t["step_ms_sum"] / n,
            "particles_final": self._last_particles, "particles_mean": t["particles_sum"] / n,
            "particles_max": t["particles_max"], "duration_s": (self._last_ns - self._first_ns) * 1e-9,
            "lost_scans": t["lost"], "converged_at_end": self._last_converged,
            "converged_after_s": self._converged_at[0] if self._converged_at else None,
            "converged_after_driving_s": self._converged_at[1] if self._converged_at else None,
            "lost_at_end_scans": self._lost_tail,
            "lost_at_end_from_s": (self._lost_from_ns - self._first_ns) * 1e-9 if self._lost_tail else None,
        })
        return out

    def full_run(self) -> LocalizationRun:
        """The whole run read back from the files (for scoring against ground truth)."""
        from datasets.trajectory_io import read_tum

        self.flush()
        poses = read_tum(self.out / "trajectory.tum")
        m2o = read_tum(self.out / "map_to_odom.tum")
        table = np.loadtxt(self.out / "covariance.csv", delimiter=",", skiprows=1, ndmin=2)
        run = LocalizationRun()
        n = len(poses)
        run.stamps_ns = poses.stamps_ns
        run.poses = planar(poses.poses)
        run.map_to_odom = planar(m2o.poses)
        run.odom_poses = planar(np.linalg.inv(m2o.poses) @ poses.poses)
        cov = np.zeros((n, 3, 3))
        cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 0], cov[:, 1, 1], cov[:, 2, 2] = (
            table[:, 1], table[:, 2], table[:, 2], table[:, 3], table[:, 4])
        run.covariances = cov
        run.particles = table[:, 5].astype(np.int64)
        run.converged = table[:, 6].astype(bool)
        run.updated = run.lost = np.zeros(n, bool)
        run.step_ms = np.zeros(n)
        return run
