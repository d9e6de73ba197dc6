"""Records -> ROS messages: rosbags message objects (`RecordMessages`) and, for the high-rate
records, their CDR bytes written directly (`cdr_encoders`), for the bag writer and the live topics.

The message type follows from the record type (`MESSAGE_OF`): ImuSample -> sensor_msgs/Imu,
LidarScan -> sensor_msgs/PointCloud2, LaserScan2D -> sensor_msgs/LaserScan, WheelOdometry ->
nav_msgs/Odometry, PoseStamped -> geometry_msgs/PoseStamped, GnssFix -> sensor_msgs/NavSatFix;
StaticTransform lists -> tf2_msgs/TFMessage. A LiDAR scan is laid out like one vendor's driver
(`LIDAR_LAYOUTS`), each with its own per-point time convention, so that readers can be tested
against all of them.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from datasets.errors import DatasetError
from datasets.point_fields import point_dtype
from datasets.records import (
    GnssFix, ImuSample, LaserScan2D, LidarScan, PoseStamped, StaticTransform, WheelOdometry,
)
from datasets.transforms import to_xyz_quat_xyzw

# sensor_msgs/PointField datatypes
INT8, UINT8, INT16, UINT16, INT32, UINT32, FLOAT32, FLOAT64 = range(1, 9)

# name -> (fields as (name, offset, datatype), point_step). Offsets copy the drivers' own layouts,
# padding included (velodyne's PCL-aligned points leave gaps; robosense packs a float64 unaligned).
LIDAR_LAYOUTS: dict[str, tuple[tuple[tuple[str, int, int], ...], int]] = {
    # rslidar_sdk: absolute float64 seconds per point
    "robosense": ((("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 12, FLOAT32),
                   ("ring", 16, UINT16), ("timestamp", 18, FLOAT64)), 26),
    # velodyne_pointcloud PointXYZIRT through PCL: float32 seconds relative to the header stamp
    "velodyne": ((("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 16, FLOAT32),
                  ("ring", 20, UINT16), ("time", 24, FLOAT32)), 32),
    # ouster-ros: uint32 nanoseconds from the scan start (the header stamp)
    "ouster": ((("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 12, FLOAT32),
                ("t", 16, UINT32), ("reflectivity", 20, UINT16), ("ring", 22, UINT16),
                ("ambient", 24, UINT16), ("range", 28, UINT32)), 32),
    # livox (CustomMsg converted to a cloud): uint32 nanoseconds from the header stamp, line = ring
    "livox": ((("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 12, FLOAT32),
               ("tag", 16, UINT8), ("line", 17, UINT8), ("offset_time", 20, UINT32)), 24),
    # PCL PointXYZI (drivers and filters that drop the point times): no per-point time at all
    "xyzi": ((("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 16, FLOAT32)), 32),
}


def translation_quat_xyzw(T) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """One (4, 4) transform -> translation (x, y, z) and quaternion (qx, qy, qz, qw), qw >= 0, as floats.

    The closed form scipy's Rotation.from_matrix uses (Markley: the largest of the diagonal and the
    trace picks the branch) on plain floats: one message costs microseconds instead of a Rotation object.
    """
    (m00, m01, m02, tx), (m10, m11, m12, ty), (m20, m21, m22, tz) = np.asarray(T, dtype=np.float64)[:3].tolist()
    off_orthogonal = max(abs(m00 * m00 + m01 * m01 + m02 * m02 - 1.0), abs(m10 * m10 + m11 * m11 + m12 * m12 - 1.0),
                         abs(m20 * m20 + m21 * m21 + m22 * m22 - 1.0), abs(m00 * m10 + m01 * m11 + m02 * m12),
                         abs(m00 * m20 + m01 * m21 + m02 * m22), abs(m10 * m20 + m11 * m21 + m12 * m22))
    if not off_orthogonal <= 1e-12:  # scipy projects such a matrix onto SO(3) first (or rejects NaN)
        xyz, quat = to_xyz_quat_xyzw(np.asarray(T, dtype=np.float64))
        return tuple(xyz.tolist()), tuple(quat.tolist())
    trace = m00 + m11 + m22
    # the first maximum of (m00, m11, m22, trace), as argmax picks it
    if m00 >= m11 and m00 >= m22 and m00 >= trace:
        q = [1.0 - trace + 2.0 * m00, m10 + m01, m20 + m02, m21 - m12]
    elif m11 >= m22 and m11 >= trace:
        q = [m01 + m10, 1.0 - trace + 2.0 * m11, m21 + m12, m02 - m20]
    elif m22 >= trace:
        q = [m02 + m20, m12 + m21, 1.0 - trace + 2.0 * m22, m10 - m01]
    else:
        q = [m21 - m12, m02 - m20, m10 - m01, 1.0 + trace]
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if q[3] < 0:
        norm = -norm
    return (tx, ty, tz), (q[0] / norm, q[1] / norm, q[2] / norm, q[3] / norm)


def layout_dtype(layout: str) -> np.dtype:
    """The little-endian numpy structured dtype of one vendor layout (itemsize = point_step)."""
    fields, step = LIDAR_LAYOUTS[layout]
    return point_dtype(tuple((name, offset, datatype, 1) for name, offset, datatype in fields), step, False)


def cloud_array(rec: LidarScan, layout: str) -> np.ndarray:
    """The points of `rec` as one vendor layout's structured array (its PointCloud2 data)."""
    n = len(rec)
    cloud = np.zeros(n, dtype=layout_dtype(layout))
    cloud["x"], cloud["y"], cloud["z"] = rec.points[:, 0], rec.points[:, 1], rec.points[:, 2]
    if rec.intensity is not None:
        cloud["intensity"] = rec.intensity
    if layout == "xyzi":
        return cloud
    ring = rec.ring if rec.ring is not None else np.zeros(n, np.uint16)
    offset_ns = rec.point_stamps_ns - np.int64(rec.stamp_ns)
    if layout == "robosense":
        cloud["ring"] = ring
        cloud["timestamp"] = rec.point_stamps_ns / 1e9
    elif layout == "velodyne":
        cloud["ring"] = ring
        cloud["time"] = offset_ns / 1e9
    else:
        if n and offset_ns.max() <= 0 < -offset_ns.min():  # stamped at the sweep's end: counted from its start,
            offset_ns = offset_ns - offset_ns.min()        # as Ouster recordings stamped so count `t`
        if n and (offset_ns.min() < 0 or offset_ns.max() > np.iinfo(np.uint32).max):
            raise DatasetError(
                f"{layout} layout stores point times as uint32 ns after the header stamp; "
                f"this scan spans {offset_ns.min()}..{offset_ns.max()} ns")
        if layout == "ouster":
            cloud["t"] = offset_ns
            cloud["ring"] = ring
            # mm, as the Ouster driver writes it; a point without a return (nan) has range 0, as there
            cloud["range"] = np.round(np.nan_to_num(np.linalg.norm(rec.points, axis=1), nan=0.0) * 1000.0)
        else:
            cloud["offset_time"] = offset_ns
            cloud["line"] = ring
    return cloud


def tf_message_to_cdr(transforms: list[StaticTransform], stamp_ns: int) -> bytes:
    """tf2_msgs/msg/TFMessage bytes, as rosbags serialises `RecordMessages.tf`'s message."""
    from datasets import cdr_fast

    return cdr_fast.tf_message_to_cdr(stamp_ns, [(tr.parent, tr.child, *translation_quat_xyzw(tr.T_parent_child))
                                                 for tr in transforms])


class RecordMessages:
    """Builds rosbags message objects from records for one ROS version."""

    def __init__(self, store, ros1: bool, lidar_layout: str):
        self.store = store
        self.ros1 = ros1
        self.layout = lidar_layout
        self.T = store.types

    def time(self, stamp_ns: int):
        sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
        return self.T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec)

    def header(self, stamp_ns: int, frame: str):
        Header = self.T["std_msgs/msg/Header"]
        if self.ros1:
            return Header(seq=0, stamp=self.time(stamp_ns), frame_id=frame)
        return Header(stamp=self.time(stamp_ns), frame_id=frame)

    def vector3(self, v):
        return self.T["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def quaternion(self, q_xyzw):
        return self.T["geometry_msgs/msg/Quaternion"](x=float(q_xyzw[0]), y=float(q_xyzw[1]), z=float(q_xyzw[2]), w=float(q_xyzw[3]))

    def pose(self, T: np.ndarray):
        xyz, q = translation_quat_xyzw(T)
        point = self.T["geometry_msgs/msg/Point"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))
        return self.T["geometry_msgs/msg/Pose"](position=point, orientation=self.quaternion(q))

    def imu(self, rec: ImuSample):
        unknown = np.zeros(9)
        unknown[0] = -1.0  # sensor_msgs/Imu: no orientation estimate
        return self.T["sensor_msgs/msg/Imu"](
            header=self.header(rec.stamp_ns, rec.frame),
            orientation=self.quaternion((0.0, 0.0, 0.0, 1.0)), orientation_covariance=unknown,
            angular_velocity=self.vector3(rec.gyro), angular_velocity_covariance=np.zeros(9),
            linear_acceleration=self.vector3(rec.accel), linear_acceleration_covariance=np.zeros(9),
        )

    def pointcloud(self, rec: LidarScan):
        fields, step = LIDAR_LAYOUTS[self.layout]
        n = len(rec)
        cloud = cloud_array(rec, self.layout)
        PointField = self.T["sensor_msgs/msg/PointField"]
        return self.T["sensor_msgs/msg/PointCloud2"](
            header=self.header(rec.stamp_ns, rec.frame), height=1, width=n,
            fields=[PointField(name=name, offset=off, datatype=dt, count=1) for name, off, dt in fields],
            is_bigendian=False, point_step=step, row_step=step * n,
            data=np.frombuffer(cloud.tobytes(), dtype=np.uint8), is_dense=bool(np.isfinite(rec.points).all()),
        )

    def laserscan(self, rec: LaserScan2D):
        n = rec.ranges_m.shape[0]
        intensities = rec.intensities if rec.intensities is not None else np.zeros(0, np.float32)
        return self.T["sensor_msgs/msg/LaserScan"](
            header=self.header(rec.stamp_ns, rec.frame),
            angle_min=float(rec.angle_min_rad), angle_max=float(rec.angle_min_rad + rec.angle_increment_rad * max(n - 1, 0)),
            angle_increment=float(rec.angle_increment_rad), time_increment=float(rec.time_increment_s),
            scan_time=float(rec.time_increment_s * n), range_min=float(rec.range_min_m), range_max=float(rec.range_max_m),
            ranges=rec.ranges_m.astype(np.float32), intensities=np.asarray(intensities, np.float32),
        )

    def odometry(self, rec: WheelOdometry):
        T = self.T
        return T["nav_msgs/msg/Odometry"](
            header=self.header(rec.stamp_ns, rec.frame), child_frame_id=rec.child_frame,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(rec.T_odom_base), covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](
                twist=T["geometry_msgs/msg/Twist"](linear=self.vector3(rec.linear_mps), angular=self.vector3(rec.angular_radps)),
                covariance=np.zeros(36)),
        )

    def posestamped(self, rec: PoseStamped):
        return self.T["geometry_msgs/msg/PoseStamped"](header=self.header(rec.stamp_ns, rec.frame), pose=self.pose(rec.T))

    def navsatfix(self, rec: GnssFix):
        status = self.T["sensor_msgs/msg/NavSatStatus"](status=0, service=1)  # STATUS_FIX, SERVICE_GPS
        return self.T["sensor_msgs/msg/NavSatFix"](
            header=self.header(rec.stamp_ns, rec.frame), status=status,
            latitude=float(rec.latitude_deg), longitude=float(rec.longitude_deg), altitude=float(rec.altitude_m),
            position_covariance=rec.covariance.reshape(9).copy(), position_covariance_type=3,  # COVARIANCE_TYPE_KNOWN
        )

    def tf(self, transforms: list[StaticTransform], stamp_ns: int):
        T = self.T
        out = []
        for tr in transforms:
            xyz, q = translation_quat_xyzw(tr.T_parent_child)
            out.append(T["geometry_msgs/msg/TransformStamped"](
                header=self.header(stamp_ns, tr.parent), child_frame_id=tr.child,
                transform=T["geometry_msgs/msg/Transform"](translation=self.vector3(xyz), rotation=self.quaternion(q))))
        return T["tf2_msgs/msg/TFMessage"](transforms=out)


# record type -> (message type, builder method name)
MESSAGE_OF: dict[type, tuple[str, str]] = {
    ImuSample: ("sensor_msgs/msg/Imu", "imu"),
    LidarScan: ("sensor_msgs/msg/PointCloud2", "pointcloud"),
    LaserScan2D: ("sensor_msgs/msg/LaserScan", "laserscan"),
    WheelOdometry: ("nav_msgs/msg/Odometry", "odometry"),
    PoseStamped: ("geometry_msgs/msg/PoseStamped", "posestamped"),
    GnssFix: ("sensor_msgs/msg/NavSatFix", "navsatfix"),
}
TF_MSGTYPE = "tf2_msgs/msg/TFMessage"


def cdr_encoders(lidar_layout: str) -> dict[type, Callable]:
    """record type -> its CDR bytes written directly (the bytes rosbags serialises from `RecordMessages`'
    message), for the high-rate records; the others take the message path."""
    from datasets import cdr_fast

    fields, step = LIDAR_LAYOUTS[lidar_layout]
    fields_cdr = cdr_fast.pointfields_cdr(fields)

    def imu(rec: ImuSample) -> bytes:
        return cdr_fast.imu_to_cdr(rec.stamp_ns, rec.frame, rec.gyro, rec.accel)

    def odometry(rec: WheelOdometry) -> bytes:
        xyz, quat = translation_quat_xyzw(rec.T_odom_base)
        return cdr_fast.odometry_to_cdr(rec.stamp_ns, rec.frame, rec.child_frame, xyz, quat, rec.linear_mps,
                                        rec.angular_radps)

    def pointcloud(rec: LidarScan) -> bytes:
        cloud = cloud_array(rec, lidar_layout)
        return cdr_fast.pointcloud2_to_cdr(rec.stamp_ns, rec.frame, fields_cdr, step, len(rec), cloud.view(np.uint8),
                                           bool(np.isfinite(rec.points).all()))

    return {ImuSample: imu, WheelOdometry: odometry, LidarScan: pointcloud}
