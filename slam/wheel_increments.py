"""The wheel odometry between scans, in the body frame: the motion guess of a LiDAR-only step and
the increment factor of a LIO step; and odometry whose child frame is not the base moved onto it."""

from __future__ import annotations

import numpy as np

from datasets.records import WheelOdometry
from datasets.transforms import invert
from slam.scan_poses import ScanPoses


def odometry_mount(child_frame: str, base_frame: str, tf, urdf: str | None = None) -> np.ndarray | None:
    """(4, 4) T_base_child of a nav_msgs/Odometry's child_frame_id (an IMU's or a wheel encoder's
    frame mounted off the base) from /tf_static or the URDF; identity for the base itself or an
    empty child frame; None when neither knows it."""
    from slam.errors import ExtrinsicsError
    from slam.extrinsics import resolve, same_frame

    child = child_frame.lstrip("/")
    if not child or same_frame(child, base_frame):
        return np.eye(4)
    try:
        return resolve("odometry", child, base_frame, None, None, tf, urdf).T_base_sensor
    except ExtrinsicsError:
        return None


def unknown_mount(topic: str, child_frame: str, base_frame: str) -> str:
    """What to tell a user whose odometry is of a frame no transform joins to the base."""
    return (f"{topic} gives the poses of '{child_frame}' (its child_frame_id), not {base_frame}, and no "
            f"/tf_static or URDF transform joins them")


def poses_in_base(T_odom_child: np.ndarray, T_base_child: np.ndarray) -> np.ndarray:
    """(N, 4, 4) the base's poses in the odometry frame from its child frame's (N, 4, 4)."""
    return T_odom_child @ invert(T_base_child)


def odometry_in_base(record: WheelOdometry, T_base_child: np.ndarray, base_frame: str) -> WheelOdometry:
    """`record` moved from its child frame to the base: the pose, and the twist of the base's origin
    (v + w x r, both rotated into the base)."""
    if np.array_equal(T_base_child, np.eye(4)):
        return record
    T_child_base = invert(T_base_child)
    R = T_base_child[:3, :3]
    linear = R @ (record.linear_mps + np.cross(record.angular_radps, T_child_base[:3, 3]))
    return WheelOdometry(record.stamp_ns, record.T_odom_base @ T_child_base, linear, R @ record.angular_radps,
                         record.frame, base_frame)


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
