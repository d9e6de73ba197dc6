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
from numba import njit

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
        j = np.minimum(np.searchsorted(t, s), len(t) - 1)
        nearest = np.minimum(np.abs(t[j] - s), np.abs(t[np.maximum(j - 1, 0)] - s))
        return (s >= t[0]) & (s <= t[-1]) & (nearest <= self.max_gap_ns)

    def poses_at(self, stamps_ns) -> np.ndarray:
        """(K,) ns -> (K, 4, 4), linear in translation, geodesic in rotation, held at the ends."""
        t, poses = self._stacked()
        if len(t) == 0:
            raise ValueError(f"{self.source}: no pose to interpolate")
        s = np.asarray(stamps_ns, dtype=np.int64).reshape(-1)
        if len(t) == 1:
            return np.repeat(poses, len(s), axis=0)
        # R_j Exp(f log(R_j^T R_j+1)) in a few compiled passes: a query is one or a few stamps,
        # where numpy's per-call cost was all of it. numpy keeps atan2, sin, cos and the matrix
        # products (its SIMD atan2 and BLAS products round differently from scalar code).
        out, j, f, R_a, skew, y, x = _intervals(t, poses, s)
        angle = np.arctan2(y, x)
        steps, near_pi = _rotation_vectors(skew, angle)
        if near_pi.any():
            from scipy.spatial.transform import Rotation

            steps[near_pi] = Rotation.from_matrix(_relative(poses, j[near_pi])).as_rotvec()
        theta, K = _scaled(steps, f)
        out[:, :3, :3] = R_a @ _rodrigues(theta, np.sin(theta), np.cos(theta), K, K @ K)
        return out

    def at(self, stamp_ns: int) -> np.ndarray:
        """(3,) x_m, y_m, yaw_rad of the odometry pose at stamp_ns (held at the ends)."""
        T = self.poses_at(np.array([stamp_ns]))[0]
        return np.array([T[0, 3], T[1, 3], np.arctan2(T[1, 0], T[0, 0])])


@njit(cache=True, nogil=True)
def _intervals(t, poses, s):
    """Per stamp (clamped to the span): the output with its translation and last row, its
    interval j and the fraction f into it, R_j, and of R_j^T R_j+1 the skew part and the atan2
    arguments of its angle (skew and symmetric parts: exact near 0, where arccos of the trace is
    not). Sums in numpy's order (its einsum and trace start from 0)."""
    n, last = len(s), len(t) - 1
    out = np.zeros((n, 4, 4))
    interval, f, R_a, skew = np.empty(n, np.int64), np.empty(n), np.empty((n, 3, 3)), np.empty((n, 3))
    y, x = np.empty(n), np.empty(n)
    M = np.empty((3, 3))
    for k in range(n):
        stamp = min(max(s[k], t[0]), t[last])
        j = min(max(np.searchsorted(t, stamp, side="right") - 1, 0), last - 1)
        interval[k] = j
        f[k] = (stamp - t[j]) / np.float64(t[j + 1] - t[j])
        for a in range(3):
            out[k, a, 3] = poses[j, a, 3] + (poses[j + 1, a, 3] - poses[j, a, 3]) * f[k]
            for b in range(3):
                R_a[k, a, b] = poses[j, a, b]
                acc = 0.0
                for c in range(3):
                    acc += poses[j, c, a] * poses[j + 1, c, b]
                M[a, b] = acc
        out[k, 3, 3] = 1.0
        skew[k, 0], skew[k, 1], skew[k, 2] = M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]
        y[k] = 0.5 * np.sqrt(skew[k, 0] * skew[k, 0] + skew[k, 1] * skew[k, 1] + skew[k, 2] * skew[k, 2])
        x[k] = 0.5 * (((0.0 + M[0, 0]) + M[1, 1]) + M[2, 2] - 1.0)
    return out, interval, f, R_a, skew, y, x


@njit(cache=True, nogil=True)
def _rotation_vectors(skew, angle):
    """(K, 3) skew parts (2 sin(angle) axis) and angles -> rotation vectors, and which lie near pi
    (the skew part vanishes there: scipy's quaternion route takes them)."""
    n = len(angle)
    out, near_pi = np.empty((n, 3)), np.empty(n, np.bool_)
    for k in range(n):
        norm = np.sqrt(skew[k, 0] * skew[k, 0] + skew[k, 1] * skew[k, 1] + skew[k, 2] * skew[k, 2])
        scale = angle[k] / max(norm, 1e-300) if norm > 1e-12 else 0.5
        for a in range(3):
            out[k, a] = skew[k, a] * scale
        near_pi[k] = angle[k] > np.pi - 1e-3
    return out, near_pi


def _relative(poses: np.ndarray, j: np.ndarray) -> np.ndarray:
    return np.einsum("kji,kjl->kil", poses[j, :3, :3], poses[j + 1, :3, :3])


@njit(cache=True, nogil=True)
def _scaled(steps, f):
    """The rotation vectors f * step: their angles and skew matrices."""
    n = len(f)
    v, theta, K = np.empty((n, 3)), np.empty(n), np.zeros((n, 3, 3))
    for k in range(n):
        for a in range(3):
            v[k, a] = steps[k, a] * f[k]
        theta[k] = np.sqrt(v[k, 0] * v[k, 0] + v[k, 1] * v[k, 1] + v[k, 2] * v[k, 2])
        K[k, 0, 1], K[k, 0, 2], K[k, 1, 2] = -v[k, 2], v[k, 1], -v[k, 0]
        K[k, 1, 0], K[k, 2, 0], K[k, 2, 1] = v[k, 2], -v[k, 1], v[k, 0]
    return theta, K


@njit(cache=True, nogil=True)
def _rodrigues(theta, sin, cos, K, KK):
    """Rodrigues' formula I + a K + b K^2 (series near zero), as datasets.transforms.exp_so3."""
    n = len(theta)
    R = np.empty((n, 3, 3))
    for k in range(n):
        if theta[k] < 1e-8:
            a, b = 1.0 - theta[k] * theta[k] / 6, 0.5 - theta[k] * theta[k] / 24
        else:
            a, b = sin[k] / theta[k], (1.0 - cos[k]) / (theta[k] * theta[k])
        for r in range(3):
            for c in range(3):
                R[k, r, c] = ((1.0 if r == c else 0.0) + a * K[k, r, c]) + b * KK[k, r, c]
    return R
