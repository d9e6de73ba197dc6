"""ROS messages (as rosbags deserialises them) -> records, and the REP-145 gravity check.

Message types are named the rosbags way, `pkg/msg/Name`, for ROS 1 and ROS 2 alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from datasets.errors import DatasetError
from datasets.pointcloud import decode_pointcloud2, frame_name, stamp_ns
from datasets.records import (
    GnssFix, ImuSample, LaserScan2D, PoseStamped, StaticTransform, WheelOdometry,
)
from datasets.transforms import from_xyz_quat_xyzw


def _xyz(v) -> list[float]:
    return [v.x, v.y, v.z]


def _rigid_T(translation, rotation) -> tuple[np.ndarray | None, np.ndarray]:
    """(4, 4) from a Point/Vector3 and a Quaternion message, the quaternion normalised, or None
    when it is zero or not finite; and the quaternion (x, y, z, w) as read."""
    quat = np.array([rotation.x, rotation.y, rotation.z, rotation.w], dtype=np.float64)
    norm = np.linalg.norm(quat)
    if not np.isfinite(norm) or norm < 1e-9:
        return None, quat
    return from_xyz_quat_xyzw(_xyz(translation), quat / norm), quat


def _pose_T(pose) -> np.ndarray:
    T, quat = _rigid_T(pose.position, pose.orientation)
    if T is None:
        raise DatasetError(f"pose quaternion (x,y,z,w) {quat.tolist()} is not a rotation")
    return T


def _present(vector, covariance, what: str) -> list[float]:
    """`vector` as a list; refused where its covariance's first element is -1, which sensor_msgs/Imu
    uses for a vector the sensor does not give (an orientation-only IMU, or one without a gyro)."""
    if float(covariance[0]) == -1.0:
        raise DatasetError(f"the IMU message has no {what} ({what.replace(' ', '_')}_covariance[0] = -1: not "
                           f"present); a 6-axis IMU is needed (the odometry runs LiDAR-only with use_imu: false)")
    return _xyz(vector)


def imu_to_record(msg) -> ImuSample:
    gyro = _present(msg.angular_velocity, msg.angular_velocity_covariance, "angular velocity")
    accel = _present(msg.linear_acceleration, msg.linear_acceleration_covariance, "linear acceleration")
    return ImuSample(stamp_ns(msg.header), gyro, accel, frame_name(msg.header.frame_id))


def laserscan_to_record(msg) -> LaserScan2D:
    intensities = np.asarray(msg.intensities, dtype=np.float32)
    ranges = np.asarray(msg.ranges, dtype=np.float64)
    return LaserScan2D(
        stamp_ns=stamp_ns(msg.header), angle_min_rad=float(msg.angle_min), angle_increment_rad=float(msg.angle_increment),
        ranges_m=ranges, range_min_m=float(msg.range_min), range_max_m=float(msg.range_max),
        frame=frame_name(msg.header.frame_id),
        intensities=intensities if intensities.shape[0] == ranges.shape[0] else None,
        time_increment_s=float(msg.time_increment),
    )


def odometry_to_record(msg) -> WheelOdometry:
    return WheelOdometry(
        stamp_ns=stamp_ns(msg.header), T_odom_base=_pose_T(msg.pose.pose),
        linear_mps=_xyz(msg.twist.twist.linear), angular_radps=_xyz(msg.twist.twist.angular),
        frame=frame_name(msg.header.frame_id), child_frame=frame_name(msg.child_frame_id),
    )


def posestamped_to_record(msg) -> PoseStamped:
    return PoseStamped(stamp_ns(msg.header), _pose_T(msg.pose), frame_name(msg.header.frame_id))


def navsatfix_to_record(msg) -> GnssFix:
    cov = np.asarray(msg.position_covariance, dtype=np.float64).reshape(3, 3)
    return GnssFix(stamp_ns(msg.header), float(msg.latitude), float(msg.longitude), float(msg.altitude), cov,
                   frame_name(msg.header.frame_id))


def tfmessage_to_transforms(msg) -> list[StaticTransform]:
    """Each TransformStamped as `T_parent_child` (parent = header.frame_id, leading '/' removed)."""
    out = []
    for tr in msg.transforms:
        T, _ = _rigid_T(tr.transform.translation, tr.transform.rotation)
        if T is None:
            raise DatasetError(f"transform {tr.header.frame_id} -> {tr.child_frame_id} has no valid rotation")
        out.append(StaticTransform(frame_name(tr.header.frame_id), frame_name(tr.child_frame_id), T))
    return out


# message type -> (topic kind, converter)
CONVERTERS: dict[str, tuple[str, Callable[[Any], Any]]] = {
    "sensor_msgs/msg/PointCloud2": ("lidar", decode_pointcloud2),
    "sensor_msgs/msg/Imu": ("imu", imu_to_record),
    "nav_msgs/msg/Odometry": ("odom", odometry_to_record),
    "sensor_msgs/msg/LaserScan": ("scan", laserscan_to_record),
    "geometry_msgs/msg/PoseStamped": ("pose", posestamped_to_record),
    "sensor_msgs/msg/NavSatFix": ("fix", navsatfix_to_record),
    "tf2_msgs/msg/TFMessage": ("tf", tfmessage_to_transforms),
}
KIND_OF = {msgtype: kind for msgtype, (kind, _) in CONVERTERS.items()}


def to_record(msgtype: str, msg):
    """Convert one deserialised message; TFMessage gives a list of StaticTransform."""
    try:
        convert = CONVERTERS[msgtype][1]
    except KeyError:
        raise DatasetError(f"no record for message type {msgtype}") from None
    return convert(msg)


STANDARD_GRAVITY_MPS2 = 9.80665


def gravity_in_si_units(magnitude_mps2: float, gravity_mps2: float = STANDARD_GRAVITY_MPS2) -> bool:
    """Whether a specific force at rest (or averaged over a drive) is g's within half of it: a MEMS
    bias is tenths of m/s^2, readings in g (1.0) or cm/s^2 (981) are not."""
    return abs(magnitude_mps2 - gravity_mps2) < 0.5 * gravity_mps2


@dataclass(frozen=True)
class GravityCheck:
    """Where the mean specific force of an IMU points (REP-145 expects +z at about 9.81 m/s^2).

    axis : '+x', '-x', '+y', ... the axis carrying most of the mean accel.  magnitude_mps2 : |mean|.
    alignment : cosine between the mean and that axis (1 = exactly on it).
    R_rep145_imu : (3, 3) axis-permuting rotation taking IMU-frame vectors to a frame with gravity on +z.
    """

    axis: str
    magnitude_mps2: float
    alignment: float
    R_rep145_imu: np.ndarray

    @property
    def rep145(self) -> bool:
        return self.axis == "+z"

    @property
    def si_units(self) -> bool:
        return gravity_in_si_units(self.magnitude_mps2)

    def describe(self, mounted: str | None = None) -> str:
        """One line; mounted: the static transform ('base_link -> imu_link') that already turns
        gravity onto the base's +z, where the bag holds one."""
        where = f"gravity on {self.axis} ({self.magnitude_mps2:.2f} m/s^2)"
        if self.rep145:
            axis = "as REP-145 expects"
        elif mounted is not None:  # the mount is known: nothing for the user to pass
            axis = f"not +z as REP-145 expects, but /tf_static's {mounted} turns it onto the base's +z"
        else:
            axis = "not +z as REP-145 expects: pass the IMU rotation explicitly"
        if self.si_units:
            return f"{where}, {axis}"
        units = "not about 9.81 m/s^2: accelerations in g or another unit instead of m/s^2?"
        return f"{where}, {units}" + ("" if self.rep145 else f"; {axis}")


def gravity_check(accel_mps2: np.ndarray) -> GravityCheck:
    """accel_mps2 : (N, 3) or (3,) accelerometer readings, ideally at rest or slow motion."""
    mean = np.asarray(accel_mps2, dtype=np.float64).reshape(-1, 3).mean(axis=0)
    magnitude = float(np.linalg.norm(mean))
    if not np.isfinite(magnitude) or magnitude < 1e-6:
        raise DatasetError("IMU accelerations average to zero: cannot tell where gravity is")
    index = int(np.argmax(np.abs(mean)))
    sign = 1.0 if mean[index] > 0 else -1.0
    axis = ("+" if sign > 0 else "-") + "xyz"[index]
    # Rotation mapping the gravity axis onto +z (a proper rotation between coordinate axes).
    e = np.zeros(3)
    e[index] = sign
    z = np.array([0.0, 0.0, 1.0])
    if np.allclose(e, z):
        R = np.eye(3)
    elif np.allclose(e, -z):
        R = np.diag([1.0, -1.0, -1.0])
    else:
        axis_vec = np.cross(e, z)
        K = np.array([[0, -axis_vec[2], axis_vec[1]], [axis_vec[2], 0, -axis_vec[0]], [-axis_vec[1], axis_vec[0], 0]])
        R = np.eye(3) + K + K @ K  # 90-degree Rodrigues: sin = 1, 1 - cos = 1
    return GravityCheck(axis, magnitude, float(abs(mean[index]) / magnitude), R)
