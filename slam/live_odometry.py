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
  So is a scan before the oldest pose, with the velocity of the first `velocity_window_s`: a log
  whose first scan precedes its first odometry (FR079's by 1 ms) has it placed, as offline.
"""

from __future__ import annotations

import threading

import numpy as np

from datasets.live_buffer import TopicStats
from datasets.records import WheelOdometry
from datasets.transforms import invert, se2, yaw_of
from slam.odometry_history import ADDED, OdometryHistory


class OdometryWindow:
    """Thread-safe window of (stamp_ns, T_odom_base (4, 4)) in the bridged odometry frame, kept
    in a bounded `OdometryHistory`."""

    def __init__(self, stats: TopicStats, window_s: float = 10.0, max_speed_mps: float = 40.0,
                 max_yaw_rate_radps: float = 6.0, max_gap_s: float = 0.5, max_extrapolation_s: float = 0.2,
                 velocity_window_s: float = 0.1):
        self.stats = stats
        self.max_speed_mps = max_speed_mps
        self.max_yaw_rate_radps = max_yaw_rate_radps
        self.max_extrapolation_ns = int(max_extrapolation_s * 1e9)
        self.velocity_window_ns = int(velocity_window_s * 1e9)
        self._history = OdometryHistory(window_s, max_gap_s, "live odometry")
        self._raw_last: np.ndarray | None = None
        self.T_odom_odomraw = np.eye(4)   # bridged frame <- the robot's odometry frame
        self.jumps = 0
        self._lock = threading.Lock()

    @property
    def frame(self) -> str:
        return self._history.frame

    def add(self, record: WheelOdometry) -> None:
        stamp = int(record.stamp_ns)
        raw = record.T_odom_base
        with self._lock:
            self._history.frame = record.frame or self._history.frame
            newest = self._history.span_ns[1] if len(self._history) else None
            ahead = newest is None or stamp > newest   # never a duplicate nor too old
            T_odom_odomraw = self.T_odom_odomraw
            jumped = ahead and self._raw_last is not None and newest is not None \
                and self._jumped(self._raw_last, raw, (stamp - newest) * 1e-9)
            if jumped:
                # Continue from the last bridged pose: T_odom_odomraw maps the new raw pose onto it.
                T_odom_odomraw = self._history.newest_pose @ invert(raw)
            status = self._history.insert(stamp, T_odom_odomraw @ raw)
            if status != ADDED:
                self.stats.drop(status)
                return
            if ahead:
                self.T_odom_odomraw, self._raw_last = T_odom_odomraw, raw
                self.jumps += int(jumped)
        self.stats.count("processed")

    def _jumped(self, T_a: np.ndarray, T_b: np.ndarray, dt_s: float) -> bool:
        step = invert(T_a) @ T_b
        distance = float(np.hypot(step[0, 3], step[1, 3]))
        turn = abs(float(yaw_of(step)))
        dt_s = max(dt_s, 0.02)  # stamps closer than a driver's period: judge against 20 ms
        return distance > self.max_speed_mps * dt_s or turn > self.max_yaw_rate_radps * dt_s

    def __len__(self) -> int:
        with self._lock:
            return len(self._history)

    def newest_ns(self) -> int | None:
        with self._lock:
            return self._history.span_ns[1] if len(self._history) else None

    def track(self, lo_ns: int, hi_ns: int) -> OdometryHistory | None:
        """The odometry around [lo_ns, hi_ns], extrapolated past either end when allowed;
        None when it does not reach there (the scan has no odometry coverage)."""
        with self._lock:
            first = self._history.span_ns[0] if len(self._history) else None
            if len(self._history) < 2 or lo_ns < first - self.max_extrapolation_ns:
                return None
            # before the first pose: with the first poses' motion to extrapolate back with
            reach_ns = max(hi_ns, first + self.velocity_window_ns) if lo_ns < first else hi_ns
            part = self._history.between(lo_ns, reach_ns, self.velocity_window_ns)
        trajectory = part.trajectory
        stamps, poses = trajectory.stamps_ns, trajectory.poses
        if hi_ns > stamps[-1]:
            ahead = hi_ns - stamps[-1]
            if ahead > self.max_extrapolation_ns:
                return None
            part.insert(hi_ns, self._extrapolate(stamps, poses, ahead))
        if lo_ns < stamps[0]:
            part.insert(lo_ns, self._extrapolate_back(stamps, poses, stamps[0] - lo_ns))
        if not part.covers(np.array([lo_ns, hi_ns])).all():
            return None
        return part

    def _extrapolate(self, stamps: np.ndarray, poses: np.ndarray, ahead_ns: int) -> np.ndarray:
        """The newest pose moved on for `ahead_ns` with the planar velocity of the recent poses."""
        j = int(np.searchsorted(stamps, stamps[-1] - self.velocity_window_ns, side="right")) - 1
        j = min(max(j, 0), len(stamps) - 2)
        dt = (stamps[-1] - stamps[j]) * 1e-9
        step = invert(poses[j]) @ poses[-1]
        scale = ahead_ns * 1e-9 / dt
        return poses[-1] @ se2(step[0, 3] * scale, step[1, 3] * scale, float(yaw_of(step)) * scale)

    def _extrapolate_back(self, stamps: np.ndarray, poses: np.ndarray, before_ns: int) -> np.ndarray:
        """The oldest pose moved back for `before_ns` with the planar velocity of the first poses."""
        j = int(np.searchsorted(stamps, stamps[0] + self.velocity_window_ns, side="left"))
        j = min(max(j, 1), len(stamps) - 1)
        dt = (stamps[j] - stamps[0]) * 1e-9
        step = invert(poses[0]) @ poses[j]
        scale = -before_ns * 1e-9 / dt
        return poses[0] @ se2(step[0, 3] * scale, step[1, 3] * scale, float(yaw_of(step)) * scale)
