"""The recent wheel odometry of a live localiser: ordered, bounded, jump-bridged, interpolated.

Defined behaviour for what a live odometry stream does wrong:
- duplicated stamps: dropped ("duplicate"); out-of-order stamps within the window: inserted in
  order; older than the window: dropped ("too_old").
- a jump (a step implying more than `max_speed_mps` or `max_yaw_rate_radps`, e.g. a driver
  restart resetting the pose): bridged. The poses from the jump on are re-expressed so that they
  continue from the pose before it (no motion assumed across the jump), counted in `jumps`; the
  correction `T_odomraw_odom` is kept, so map -> odom can still be published in the robot's own
  odometry frame.
- a scan after the newest pose: the odometry is extrapolated with the velocity of the last
  `velocity_window_s`, for at most `max_extrapolation_s`; beyond that the scan has no coverage.
"""

from __future__ import annotations

import bisect
import threading

import numpy as np

from datasets.live_buffer import TopicStats
from datasets.records import Trajectory, WheelOdometry
from datasets.transforms import invert, se2, yaw_of
from slam.localize_inputs import PoseTrack


class OdometryWindow:
    """Thread-safe window of (stamp_ns, T_odom_base (4, 4)) in the bridged odometry frame."""

    def __init__(self, stats: TopicStats, window_s: float = 10.0, max_speed_mps: float = 5.0,
                 max_yaw_rate_radps: float = 6.0, max_gap_s: float = 0.5, max_extrapolation_s: float = 0.2,
                 velocity_window_s: float = 0.1):
        self.stats = stats
        self.window_ns = int(window_s * 1e9)
        self.max_speed_mps = max_speed_mps
        self.max_yaw_rate_radps = max_yaw_rate_radps
        self.max_gap_ns = int(max_gap_s * 1e9)
        self.max_extrapolation_ns = int(max_extrapolation_s * 1e9)
        self.velocity_window_ns = int(velocity_window_s * 1e9)
        self._stamps: list[int] = []
        self._poses: list[np.ndarray] = []
        self._raw_last: np.ndarray | None = None
        self.T_odom_odomraw = np.eye(4)   # bridged frame <- the robot's odometry frame
        self.jumps = 0
        self.frame = "odom"
        self._lock = threading.Lock()

    def add(self, record: WheelOdometry) -> None:
        stamp = int(record.stamp_ns)
        with self._lock:
            self.frame = record.frame or self.frame
            newest = self._stamps[-1] if self._stamps else None
            if newest is not None and stamp <= newest - self.window_ns:
                self.stats.drop("too_old")
                return
            k = bisect.bisect_left(self._stamps, stamp)
            if k < len(self._stamps) and self._stamps[k] == stamp:
                self.stats.drop("duplicate")
                return
            raw = record.T_odom_base
            if newest is None or stamp > newest:
                if self._raw_last is not None and self._jumped(self._raw_last, raw, (stamp - newest) * 1e-9):
                    # Continue from the last bridged pose: T_odom_odomraw maps the new raw pose onto it.
                    self.T_odom_odomraw = self._poses[-1] @ invert(raw)
                    self.jumps += 1
                self._raw_last = raw
            self._stamps.insert(k, stamp)
            self._poses.insert(k, self.T_odom_odomraw @ raw)
            while self._stamps[-1] - self._stamps[0] > self.window_ns:
                self._stamps.pop(0)
                self._poses.pop(0)
        self.stats.count("processed")

    def _jumped(self, T_a: np.ndarray, T_b: np.ndarray, dt_s: float) -> bool:
        step = invert(T_a) @ T_b
        distance = float(np.hypot(step[0, 3], step[1, 3]))
        turn = abs(float(yaw_of(step)))
        dt_s = max(dt_s, 0.02)  # stamps closer than a driver's period: judge against 20 ms
        return distance > self.max_speed_mps * dt_s or turn > self.max_yaw_rate_radps * dt_s

    def newest_ns(self) -> int | None:
        with self._lock:
            return self._stamps[-1] if self._stamps else None

    def track(self, lo_ns: int, hi_ns: int) -> PoseTrack | None:
        """A PoseTrack covering [lo_ns, hi_ns], extrapolated past the newest pose when allowed;
        None when the odometry does not reach there (the scan has no odometry coverage)."""
        with self._lock:
            if len(self._stamps) < 2 or lo_ns < self._stamps[0]:
                return None
            # The poses around [lo, hi] only (and those the velocity estimate needs): interpolation
            # and deskewing cost grows with the poses handed over.
            i = max(bisect.bisect_right(self._stamps, lo_ns) - 1, 0)
            j = bisect.bisect_left(self._stamps, hi_ns) + 1
            i = min(i, bisect.bisect_left(self._stamps, self._stamps[-1] - self.velocity_window_ns) - 1)
            i = max(i, 0)
            stamps = np.array(self._stamps[i:j], np.int64)
            poses = np.array(self._poses[i:j])
        if hi_ns > stamps[-1]:
            ahead = hi_ns - stamps[-1]
            if ahead > self.max_extrapolation_ns:
                return None
            stamps = np.append(stamps, hi_ns)
            poses = np.concatenate([poses, self._extrapolate(stamps[:-1], poses, ahead)[None]])
        track = PoseTrack(Trajectory(stamps, poses, self.frame, "base_link"), "live odometry", self.max_gap_ns)
        if not track.covers(np.array([lo_ns, hi_ns])).all():
            return None
        return track

    def _extrapolate(self, stamps: np.ndarray, poses: np.ndarray, ahead_ns: int) -> np.ndarray:
        """The newest pose moved on for `ahead_ns` with the planar velocity of the recent poses."""
        j = int(np.searchsorted(stamps, stamps[-1] - self.velocity_window_ns, side="right")) - 1
        j = min(max(j, 0), len(stamps) - 2)
        dt = (stamps[-1] - stamps[j]) * 1e-9
        step = invert(poses[j]) @ poses[-1]
        scale = ahead_ns * 1e-9 / dt
        return poses[-1] @ se2(step[0, 3] * scale, step[1, 3] * scale, float(yaw_of(step)) * scale)
