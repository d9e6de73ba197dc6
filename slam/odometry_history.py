"""Odometry poses over time, interpolated at the stamp a scan stands for.

One history serves every consumer: the recording's whole odometry (offline localisation, deskewing,
references), the bounded window of a live stream (`slam.live_odometry` adds its checks on top) and
the navigation loop's last seconds of wheel odometry. Poses are T_odom_base (4, 4); between two
poses the translation is linear and the rotation geodesic, and queries beyond either end hold the
end pose (`covers` says whether a stamp is really inside).
"""

from __future__ import annotations

import bisect

import numpy as np

from datasets.records import Trajectory, WheelOdometry

ADDED, DUPLICATE, TOO_OLD = "added", "duplicate", "too_old"


class OdometryHistory:
    """Poses at ascending, unique stamps: the last `window_s` seconds of them (the default, 2 s,
    is what a control loop needs; None: unbounded).

    max_gap_s : a stamp further than this from every pose is not covered.
    """

    def __init__(self, window_s: float | None = 2.0, max_gap_s: float = 0.5, source: str = "odometry",
                 frame: str = "odom", body: str = "base_link"):
        self.window_ns = None if window_s is None else int(window_s * 1e9)
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.source, self.frame, self.body = source, frame, body
        self._stamps: list[int] = []
        self._poses: list[np.ndarray] = []
        self._arrays: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def of(cls, trajectory: Trajectory, source: str, max_gap_ns: int = 500_000_000) -> "OdometryHistory":
        """A whole trajectory (N,); of repeated stamps (CARMEN bursts) the first pose is kept."""
        t = np.asarray(trajectory.stamps_ns, dtype=np.int64)
        keep = np.r_[True, np.diff(t) > 0] if len(t) else np.zeros(0, bool)
        history = cls(None, max_gap_ns * 1e-9, source, trajectory.frame, trajectory.body)
        history.max_gap_ns = int(max_gap_ns)
        history._stamps = t[keep].tolist()
        history._poses = list(np.asarray(trajectory.poses, dtype=np.float64)[keep])
        return history

    # -- filling ------------------------------------------------------------------------------
    def add(self, odometry: WheelOdometry) -> str:
        """One odometry message; see `insert`."""
        return self.insert(int(odometry.stamp_ns), odometry.T_odom_base)

    def insert(self, stamp_ns: int, T_odom_base: np.ndarray) -> str:
        """Put a pose in its place by stamp. -> ADDED, DUPLICATE (a pose at that stamp exists) or
        TOO_OLD (before the bounded window); the window then drops what it no longer spans."""
        stamp = int(stamp_ns)
        if self.window_ns is not None and self._stamps and stamp <= self._stamps[-1] - self.window_ns:
            return TOO_OLD
        k = bisect.bisect_left(self._stamps, stamp)
        if k < len(self._stamps) and self._stamps[k] == stamp:
            return DUPLICATE
        self._stamps.insert(k, stamp)
        self._poses.insert(k, np.asarray(T_odom_base, dtype=np.float64))
        if self.window_ns is not None:
            drop = bisect.bisect_left(self._stamps, self._stamps[-1] - self.window_ns)
            del self._stamps[:drop], self._poses[:drop]
        self._arrays = None
        return ADDED

    # -- what it holds ------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def stamps_ns(self) -> list[int]:
        """The stamps held, ascending."""
        return list(self._stamps)

    def _stacked(self) -> tuple[np.ndarray, np.ndarray]:
        if self._arrays is None:
            self._arrays = (np.asarray(self._stamps, dtype=np.int64),
                            np.stack(self._poses) if self._poses else np.zeros((0, 4, 4)))
        return self._arrays

    @property
    def newest_pose(self) -> np.ndarray:
        """(4, 4) the pose at the newest stamp."""
        return self._poses[-1]

    @property
    def trajectory(self) -> Trajectory:
        stamps, poses = self._stacked()
        return Trajectory(stamps, poses, self.frame, self.body)

    @property
    def span_ns(self) -> tuple[int, int]:
        return self._stamps[0], self._stamps[-1]

    def between(self, lo_ns: int, hi_ns: int, extra_ns: int = 0) -> "OdometryHistory":
        """The poses that bracket [lo_ns, hi_ns] (and those within extra_ns before hi_ns's last
        pose), as an unbounded history of their own: interpolation and deskewing cost grows with
        the poses handed over."""
        i = max(bisect.bisect_right(self._stamps, lo_ns) - 1, 0)
        j = bisect.bisect_left(self._stamps, hi_ns) + 1
        newest = self._stamps[min(j, len(self._stamps)) - 1]
        i = max(min(i, bisect.bisect_left(self._stamps, newest - extra_ns) - 1), 0)
        part = OdometryHistory(None, self.max_gap_ns * 1e-9, self.source, self.frame, self.body)
        part.max_gap_ns = self.max_gap_ns
        part._stamps, part._poses = self._stamps[i:j], self._poses[i:j]
        return part

    # -- queries ------------------------------------------------------------------------------
    def covers(self, stamps_ns) -> np.ndarray:
        """(K,) bool: inside the span and within max_gap_s of a pose."""
        t, _ = self._stacked()
        s = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        if len(t) == 0:
            return np.zeros(len(s), bool)
        j = np.clip(np.searchsorted(t, s), 0, len(t) - 1)
        nearest = np.minimum(np.abs(t[j] - s), np.abs(t[np.maximum(j - 1, 0)] - s))
        return (s >= t[0]) & (s <= t[-1]) & (nearest <= self.max_gap_ns)

    def poses_at(self, stamps_ns) -> np.ndarray:
        """(K,) ns -> (K, 4, 4), linear in translation, geodesic in rotation, held at the ends."""
        from datasets.transforms import exp_so3

        t, poses = self._stacked()
        if len(t) == 0:
            raise ValueError(f"{self.source}: no pose to interpolate")
        s = np.clip(np.asarray(stamps_ns, dtype=np.int64).reshape(-1), t[0], t[-1])
        if len(t) == 1:
            return np.repeat(poses, len(s), axis=0)
        j = np.clip(np.searchsorted(t, s, side="right") - 1, 0, len(t) - 2)
        f = ((s - t[j]) / (t[j + 1] - t[j]).astype(np.float64))[:, None]
        R_a, R_b = poses[j, :3, :3], poses[j + 1, :3, :3]
        steps = _rotation_vectors(np.einsum("kji,kjl->kil", R_a, R_b))
        out = np.tile(np.eye(4), (len(s), 1, 1))
        out[:, :3, :3] = R_a @ exp_so3(steps * f)
        out[:, :3, 3] = poses[j, :3, 3] + (poses[j + 1, :3, 3] - poses[j, :3, 3]) * f
        return out

    def at(self, stamp_ns: int) -> np.ndarray:
        """(3,) x_m, y_m, yaw_rad of the odometry pose at stamp_ns (held at the ends)."""
        T = self.poses_at(np.array([stamp_ns]))[0]
        return np.array([T[0, 3], T[1, 3], np.arctan2(T[1, 0], T[0, 0])])


def _rotation_vectors(R: np.ndarray) -> np.ndarray:
    """(K, 3, 3) rotations -> (K, 3) rotation vectors. The angle from atan2 of the skew and
    symmetric parts (exact near 0, where arccos of the trace is not); near pi, where the skew part
    vanishes, scipy's quaternion route. Odometry steps are small: scipy for all of them costs
    more than the rest of an interpolation."""
    skew = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1)
    norm = np.linalg.norm(skew, axis=-1)                      # 2 sin(angle)
    angle = np.arctan2(0.5 * norm, 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0))
    scale = np.where(norm > 1e-12, angle / np.maximum(norm, 1e-300), 0.5)
    out = skew * scale[:, None]
    near_pi = angle > np.pi - 1e-3
    if near_pi.any():
        from scipy.spatial.transform import Rotation

        out[near_pi] = Rotation.from_matrix(R[near_pi]).as_rotvec()
    return out
