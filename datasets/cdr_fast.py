"""Direct decoding and encoding of the high-rate ROS 2 messages (Imu, Odometry, PointCloud2) as CDR bytes
(and the encoding of the simulator's TFMessage, the localiser's PoseWithCovarianceStamped, PoseArray).

rosbags' generic deserialiser builds a Python object per nested message (about 0.1 ms per IMU
sample); the decoders read the few fields a record needs with one `struct` call each (a few us), and
give the same records as `datasets.messages`. They return None for anything unexpected (big-endian
payload, truncated bytes), and the caller then takes the generic path, which reports the problem.
The encoders write the bytes rosbags' serialiser writes for the messages `datasets.bag_writer`
builds (little-endian CDR, zero padding), without building the message objects.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

import numpy as np

from datasets.errors import DatasetError
from datasets.header import frame_name
from datasets.records import ImuSample, LidarScan, WheelOdometry
from datasets.transforms import from_xyz_quat_xyzw

_STAMP = struct.Struct("<iII")  # sec, nanosec, frame_id length (little-endian CDR after the 4-byte header)
_UINT32 = struct.Struct("<I")
_SEC_NANOSEC = struct.Struct("<iI")
_FIELD_TAIL = struct.Struct("<IB3xI")  # a PointField after its name (4-aligned): offset, datatype, padding, count
_VEC3 = struct.Struct("<3d")
_F64 = struct.Struct("<d")
_POSE = struct.Struct("<7d")    # position xyz, orientation xyzw
_POSE_COV = struct.Struct("<43d")  # position xyz, orientation xyzw, covariance (6, 6) row-major
_ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR little-endian, no options
_IMU_BODY = struct.Struct("<37d")  # orientation, its covariance, gyro, covariance, accel, covariance
_ODOM_BODY = struct.Struct("<85d")  # pose (7d), covariance (36d), twist linear, angular (6d), covariance (36d)
_ZEROS9, _ZEROS36 = (0.0,) * 9, (0.0,) * 36
_IMU_ORIENTATION = (0.0, 0.0, 0.0, 1.0, -1.0) + (0.0,) * 8  # no orientation estimate: covariance[0] = -1


def _header(raw: bytes) -> tuple[int, str, int] | None:
    """(stamp_ns, frame_id, offset after the header) of a little-endian CDR message, or None."""
    if len(raw) < 16 or raw[1] != 1:  # 0x0001: CDR little-endian
        return None
    sec, nanosec, length = _STAMP.unpack_from(raw, 4)
    end = 16 + length
    if length == 0 or end > len(raw):
        return None
    frame = frame_name(raw[16:end - 1].decode("utf-8", "replace"))
    return sec * 1_000_000_000 + nanosec, frame, end


def _align(offset: int, size: int) -> int:
    """CDR alignment counts from the payload start, after the 4-byte encapsulation header."""
    return 4 + ((offset - 4 + size - 1) // size) * size


def imu_from_cdr(raw: bytes) -> ImuSample | None:
    """sensor_msgs/msg/Imu bytes -> ImuSample, or None (use the generic path)."""
    head = _header(raw)
    if head is None:
        return None
    stamp, frame, offset = head
    p = _align(offset, 8)  # orientation (4d), its covariance (9d), angular velocity (3d), covariance (9d), accel (3d), ...
    if p + 232 > len(raw):
        return None
    if _F64.unpack_from(raw, p + 128)[0] == -1.0 or _F64.unpack_from(raw, p + 224)[0] == -1.0:
        return None  # a vector marked not present: the generic path names it
    return ImuSample(stamp, _VEC3.unpack_from(raw, p + 104), _VEC3.unpack_from(raw, p + 200), frame)


def odometry_from_cdr(raw: bytes) -> WheelOdometry | None:
    """nav_msgs/msg/Odometry bytes -> WheelOdometry, or None (use the generic path, which also
    reports a quaternion that is no rotation)."""
    head = _header(raw)
    if head is None:
        return None
    stamp, frame, offset = head
    q = _align(offset, 4)
    if q + 4 > len(raw):
        return None
    (length,) = _UINT32.unpack_from(raw, q)
    if length == 0 or q + 4 + length > len(raw):
        return None
    child = frame_name(raw[q + 4:q + 3 + length].decode("utf-8", "replace"))
    p = _align(q + 4 + length, 8)  # pose (7d), covariance (36d), twist linear (3d), angular (3d)
    if p + 392 > len(raw):
        return None
    pose = _POSE.unpack_from(raw, p)
    quat = np.array(pose[3:], dtype=np.float64)
    norm = np.linalg.norm(quat)
    if not np.isfinite(norm) or norm < 1e-9:
        return None
    # The same arithmetic as datasets.messages (bit for bit: the estimator amplifies 1e-16 differences)
    T = from_xyz_quat_xyzw(list(pose[:3]), quat / norm)
    return WheelOdometry(stamp, T, _VEC3.unpack_from(raw, p + 344), _VEC3.unpack_from(raw, p + 368), frame, child)


class _Stamp(NamedTuple):
    sec: int
    nanosec: int


class _Header(NamedTuple):
    stamp: _Stamp
    frame_id: str


class _PointField(NamedTuple):
    name: str
    offset: int
    datatype: int
    count: int


class _PointCloud2(NamedTuple):
    """The fields of sensor_msgs/msg/PointCloud2 that `decode_pointcloud2` reads, `data` a view of the bytes."""

    header: _Header
    height: int
    width: int
    fields: list
    is_bigendian: bool
    point_step: int
    row_step: int
    data: np.ndarray


def _text(raw: bytes, offset: int) -> tuple[str, int] | None:
    """A CDR string at the 4-aligned `offset`: (text, offset after it), or None where it does not fit."""
    if offset + 4 > len(raw):
        return None
    (length,) = _UINT32.unpack_from(raw, offset)
    end = offset + 4 + length
    if length == 0 or end > len(raw) or raw[end - 1] != 0:
        return None
    return raw[offset + 4:end - 1].decode("utf-8"), end


def _pointcloud2_message(raw: bytes) -> _PointCloud2 | None:
    """sensor_msgs/msg/PointCloud2 bytes (little-endian CDR) -> its fields, the points' bytes viewed, not copied."""
    if len(raw) < 16 or raw[1] != 1:
        return None
    sec, nanosec = _SEC_NANOSEC.unpack_from(raw, 4)
    frame = _text(raw, 12)
    if frame is None:
        return None
    frame_id, p = frame
    p = _align(p, 4)
    if p + 12 > len(raw):
        return None
    height, width, count = struct.unpack_from("<III", raw, p)
    p += 12
    fields = []
    for _ in range(count):
        name = _text(raw, p)
        if name is None:
            return None
        p = _align(name[1], 4)
        if p + _FIELD_TAIL.size > len(raw):
            return None
        offset, datatype, field_count = _FIELD_TAIL.unpack_from(raw, p)
        fields.append(_PointField(name[0], offset, datatype, field_count))
        p += _FIELD_TAIL.size
    if p + 1 > len(raw):
        return None
    is_bigendian = raw[p] != 0
    p = _align(p + 1, 4)
    if p + 12 > len(raw):
        return None
    point_step, row_step, size = struct.unpack_from("<III", raw, p)
    p += 12
    if p + size > len(raw):
        return None
    data = np.frombuffer(raw, np.uint8, size, p)
    return _PointCloud2(_Header(_Stamp(sec, nanosec), frame_id), height, width, fields, is_bigendian,
                        point_step, row_step, data)


def pointcloud2_from_cdr(raw: bytes) -> LidarScan | None:
    """sensor_msgs/msg/PointCloud2 bytes -> LidarScan, as `datasets.messages` gives it, or None (use the
    generic path, which also names what is wrong with a cloud that cannot be decoded)."""
    from datasets.pointcloud import decode_pointcloud2  # numba: not for the encoders' users (the bag writer)

    try:
        message = _pointcloud2_message(raw)
    except UnicodeDecodeError:
        return None
    if message is None:
        return None
    try:
        return decode_pointcloud2(message)
    except (DatasetError, ValueError, TypeError):
        return None


def _padded(parts: list, length: int, size: int) -> int:
    """Append the zero padding that aligns `length` bytes (header included) to `size`; the new length."""
    aligned = _align(length, size)
    if aligned > length:
        parts.append(bytes(aligned - length))
    return aligned


def _string(text: str) -> bytes:
    data = text.encode("utf-8") + b"\0"
    return _UINT32.pack(len(data)) + data


def _header_parts(stamp_ns: int, frame: str) -> tuple[list, int]:
    """The encapsulation and std_msgs/Header (stamp, frame_id) as parts, and their length."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    frame_bytes = frame.encode("utf-8") + b"\0"
    head = _ENCAPSULATION + _STAMP.pack(sec, nanosec, len(frame_bytes)) + frame_bytes
    return [head], len(head)


def imu_to_cdr(stamp_ns: int, frame: str, gyro, accel) -> bytes:
    """sensor_msgs/msg/Imu bytes: no orientation estimate, zero covariances."""
    parts, length = _header_parts(stamp_ns, frame)
    _padded(parts, length, 8)
    parts.append(_IMU_BODY.pack(*_IMU_ORIENTATION, float(gyro[0]), float(gyro[1]), float(gyro[2]), *_ZEROS9,
                                float(accel[0]), float(accel[1]), float(accel[2]), *_ZEROS9))
    return b"".join(parts)


def odometry_to_cdr(stamp_ns: int, frame: str, child_frame: str, xyz, quat_xyzw, linear, angular) -> bytes:
    """nav_msgs/msg/Odometry bytes: the pose as translation and quaternion, zero covariances."""
    parts, length = _header_parts(stamp_ns, frame)
    length = _padded(parts, length, 4)
    child = _string(child_frame)
    parts.append(child)
    _padded(parts, length + len(child), 8)
    parts.append(_ODOM_BODY.pack(*(float(v) for v in xyz), *(float(v) for v in quat_xyzw), *_ZEROS36,
                                 float(linear[0]), float(linear[1]), float(linear[2]),
                                 float(angular[0]), float(angular[1]), float(angular[2]), *_ZEROS36))
    return b"".join(parts)


def pointfields_cdr(fields) -> bytes:
    """The `fields` sequence of sensor_msgs/msg/PointCloud2 ((name, offset, datatype) each, count 1),
    encoded to follow a 4-aligned offset (every element ends 4-aligned)."""
    parts, length = [_UINT32.pack(len(fields))], 4
    for name, offset, datatype in fields:
        text = _string(name)
        parts.append(text)
        length = _padded(parts, length + len(text), 4)
        parts.append(struct.pack("<IB", offset, datatype))
        length = _padded(parts, length + 5, 4)
        parts.append(_UINT32.pack(1))
        length += 4
    return b"".join(parts)


def pointcloud2_to_cdr(stamp_ns: int, frame: str, fields_cdr: bytes, point_step: int, width: int, data,
                       is_dense: bool) -> bytes:
    """sensor_msgs/msg/PointCloud2 bytes of one unordered cloud (height 1, little-endian points);
    `fields_cdr` from `pointfields_cdr`, `data` the points' bytes (width * point_step)."""
    parts, length = _header_parts(stamp_ns, frame)
    length = _padded(parts, length, 4)
    parts += [struct.pack("<II", 1, width), fields_cdr, b"\0"]  # height, width, fields, is_bigendian
    length = _padded(parts, length + 8 + len(fields_cdr) + 1, 4)
    parts += [struct.pack("<III", point_step, point_step * width, len(data)), data, b"\x01" if is_dense else b"\0"]
    return b"".join(parts)


def pose_with_covariance_stamped_to_cdr(stamp_ns: int, frame: str, xyz, quat_xyzw, covariance_36) -> bytes:
    """geometry_msgs/msg/PoseWithCovarianceStamped bytes: the pose as translation and quaternion,
    covariance (36 floats) over (x, y, z, roll, pitch, yaw), row-major."""
    parts, length = _header_parts(stamp_ns, frame)
    _padded(parts, length, 8)
    parts.append(_POSE_COV.pack(*(float(v) for v in xyz), *(float(v) for v in quat_xyzw), *covariance_36))
    return b"".join(parts)


def pose_array_to_cdr(stamp_ns: int, frame: str, poses_xyyaw: np.ndarray) -> bytes:
    """geometry_msgs/msg/PoseArray bytes of planar poses (x, y, yaw), laid out by numpy: a particle
    cloud's thousands of Pose objects would cost tens of milliseconds and feed the garbage collector."""
    poses = np.asarray(poses_xyyaw, dtype=np.float64).reshape(-1, 3)
    parts, length = _header_parts(stamp_ns, frame)
    length = _padded(parts, length, 4)
    parts.append(_UINT32.pack(len(poses)))
    if len(poses):
        _padded(parts, length + 4, 8)
    body = np.zeros((len(poses), 7), dtype="<f8")  # position x y z, orientation x y z w
    body[:, :2] = poses[:, :2]
    body[:, 5], body[:, 6] = np.sin(poses[:, 2] / 2), np.cos(poses[:, 2] / 2)
    parts.append(body.tobytes())
    return b"".join(parts)



def tf_message_to_cdr(stamp_ns: int, transforms: list[tuple[str, str, tuple, tuple]]) -> bytes:
    """tf2_msgs/msg/TFMessage bytes of (parent, child, xyz, quat_xyzw) transforms, all stamped `stamp_ns`."""
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    parts, length = [_ENCAPSULATION, _UINT32.pack(len(transforms))], 8
    for parent, child, xyz, quat_xyzw in transforms:
        head = struct.pack("<iI", sec, nanosec) + _string(parent)
        parts.append(head)
        length = _padded(parts, length + len(head), 4)
        text = _string(child)
        parts.append(text)
        length = _padded(parts, length + len(text), 8)
        parts.append(_POSE.pack(*(float(v) for v in xyz), *(float(v) for v in quat_xyzw)))
        length += _POSE.size
    return b"".join(parts)

# message type -> decoder of its CDR bytes (None: take the generic path)
FAST_DECODERS = {
    "sensor_msgs/msg/PointCloud2": pointcloud2_from_cdr,
    "sensor_msgs/msg/Imu": imu_from_cdr,
    "nav_msgs/msg/Odometry": odometry_from_cdr,
}
