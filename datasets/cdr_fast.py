"""Direct decoding of the high-rate ROS 2 messages (Imu, Odometry) from their CDR bytes.

rosbags' generic deserialiser builds a Python object per nested message (about 0.1 ms per IMU
sample); these read the few fields a record needs with one `struct` call each (a few us), and
give the same records as `datasets.messages`. They return None for anything unexpected (big-endian
payload, truncated bytes), and the caller then takes the generic path, which reports the problem.
"""

from __future__ import annotations

import struct

import numpy as np

from datasets.records import ImuSample, WheelOdometry
from datasets.transforms import from_xyz_quat_xyzw

_STAMP = struct.Struct("<iII")  # sec, nanosec, frame_id length (little-endian CDR after the 4-byte header)
_UINT32 = struct.Struct("<I")
_VEC3 = struct.Struct("<3d")
_POSE = struct.Struct("<7d")    # position xyz, orientation xyzw


def _header(raw: bytes) -> tuple[int, str, int] | None:
    """(stamp_ns, frame_id, offset after the header) of a little-endian CDR message, or None."""
    if len(raw) < 16 or raw[1] != 1:  # 0x0001: CDR little-endian
        return None
    sec, nanosec, length = _STAMP.unpack_from(raw, 4)
    end = 16 + length
    if length == 0 or end > len(raw):
        return None
    frame = raw[16:end - 1].decode("utf-8", "replace")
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
    p = _align(offset, 8)  # orientation (4d), its covariance (9d), angular velocity (3d), covariance (9d), accel (3d)
    if p + 224 > len(raw):
        return None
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
    child = raw[q + 4:q + 3 + length].decode("utf-8", "replace")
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


# message type -> decoder of its CDR bytes (None: take the generic path)
FAST_DECODERS = {
    "sensor_msgs/msg/Imu": imu_from_cdr,
    "nav_msgs/msg/Odometry": odometry_from_cdr,
}
