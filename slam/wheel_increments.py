"""The wheel odometry between scans, in the body frame: the motion guess of a LiDAR-only step and
the increment factor of a LIO step."""

from __future__ import annotations

import numpy as np

from datasets.records import WheelOdometry
from datasets.transforms import invert
from slam.scan_poses import ScanPoses


class WheelIncrements:
    """T_base_body, T_body_base : (4, 4); `prev` is the wheel odometry at the previous scan."""

    def __init__(self, use_wheel_odometry: bool, T_base_body: np.ndarray, T_body_base: np.ndarray):
        self.use = use_wheel_odometry
        self.T_base_body, self.T_body_base = T_base_body, T_body_base
        self.prev: WheelOdometry | None = None

    def body_increment(self, a: WheelOdometry, b: WheelOdometry) -> np.ndarray:
        """(4, 4) the wheel odometry's motion from `a` to `b`, in the body frame."""
        return self.T_body_base @ invert(a.T_odom_base) @ b.T_odom_base @ self.T_base_body

    def between(self, odom: WheelOdometry | None) -> np.ndarray | None:
        """(4, 4) the increment since the previous scan's odometry, or None; `odom` becomes the previous."""
        if odom is None or not self.use:
            return None
        prev, self.prev = self.prev, odom
        if prev is None:
            return None
        return self.body_increment(prev, odom)

    def motion_guess(self, t_prev: int, t_ns: int, odom: WheelOdometry | None, scans: ScanPoses) -> np.ndarray:
        """(4, 4) the body's motion from the previous scan to this one: the wheel odometry's where it
        was interpolated at both scan times (along a degenerate row the registration keeps to its
        guess, and the wheels measure this interval instead of repeating the last), else KISS-ICP's
        constant velocity."""
        prev = self.prev
        if self.use and odom is not None and prev is not None and prev.stamp_ns == t_prev and odom.stamp_ns == t_ns:
            return self.body_increment(prev, odom)
        return scans.constant_velocity_delta(t_ns)
