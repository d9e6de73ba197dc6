"""ROS 2 CDR payloads of the live topics <-> records, through rosbags' typestore (no Zenoh here).

Incoming bytes come from other processes and are untrusted: every failure to decode, including a
payload of another type that happens to parse, becomes one `MalformedMessageError`. Decoding is
strict: the payload must start with a CDR encapsulation header and be exactly as long as the
message it decodes to (rosbags checks this, give or take the final alignment padding), which
catches most wrong-type payloads.

Outgoing messages are built with the same builders the bag writer uses (`datasets.record_messages`), plus the
localisation and control types: PoseWithCovarianceStamped, PoseArray, Twist.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, NamedTuple

import numpy as np

from datasets.bag_stamps import finite_values
from datasets.errors import DatasetError
from datasets.messages import to_record
from datasets.pointcloud import stamp_ns
from datasets.records import StaticTransform
from datasets.transforms import from_xyz_quat_xyzw, se2, yaw_of

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
LASERSCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
TFMESSAGE = "tf2_msgs/msg/TFMessage"
POSE_COV_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
POSE_ARRAY = "geometry_msgs/msg/PoseArray"
TWIST = "geometry_msgs/msg/Twist"
IMU = "sensor_msgs/msg/Imu"
DISTROS = ("humble", "jazzy")

_CDR_HEADERS = (b"\x00\x01\x00\x00", b"\x00\x00\x00\x00")  # little / big endian plain CDR
_MAX_COMMAND = 50.0  # |v| m/s, |omega| rad/s beyond any ground robot: random bytes, not a command


class MalformedMessageError(DatasetError):
    """A payload cannot be decoded as the message type its topic carries."""


class PoseWithCovariance2D(NamedTuple):
    """geometry_msgs/PoseWithCovarianceStamped reduced to the plane.

    pose : (3,) x_m, y_m, yaw_rad.  covariance : (3, 3) over (x, y, yaw).
    """

    stamp_ns: int
    pose: np.ndarray
    covariance: np.ndarray
    frame: str


class VelocityCommand(NamedTuple):
    """geometry_msgs/Twist as a planar command: forward speed and yaw rate."""

    v_mps: float
    omega_radps: float


@lru_cache(maxsize=2)
def typestore(distro: str = "humble"):
    from rosbags.typesys import Stores, get_typestore

    if distro not in DISTROS:
        raise DatasetError(f"unknown ROS 2 distribution '{distro}' (known: {', '.join(DISTROS)})")
    return get_typestore(Stores.ROS2_HUMBLE if distro == "humble" else Stores.ROS2_JAZZY)


def type_hash(msgtype: str, distro: str = "humble") -> str:
    """RIHS01 hash of a message type as rosbags computes it (`RIHS01_<64 hex>`)."""
    return typestore(distro).hash_rihs01(msgtype)


# --- bytes <-> messages -------------------------------------------------------------------------

def decode(msgtype: str, payload: bytes, distro: str = "humble"):
    """CDR bytes -> rosbags message of `msgtype`; MalformedMessageError when they are not one."""
    store = typestore(distro)
    if len(payload) < 4 or bytes(payload[:4]) not in _CDR_HEADERS:
        raise MalformedMessageError(f"{msgtype}: {len(payload)} bytes without a CDR encapsulation header")
    try:
        return store.deserialize_cdr(payload, msgtype)
    except Exception as exc:  # rosbags raises its SerdeError, struct/index/value/unicode errors on bad bytes
        raise MalformedMessageError(f"{msgtype}: cannot decode {len(payload)} bytes ({type(exc).__name__}: {exc})") from None


def encode(msgtype: str, message, distro: str = "humble") -> bytes:
    return bytes(typestore(distro).serialize_cdr(message, msgtype))


def ros1_to_ros2(message, msgtype: str, distro: str = "humble"):
    """A ROS 1 message (rosbags object) -> the ROS 2 message of the same type, field by field
    (Header.seq dropped; time and duration keep sec/nanosec)."""
    store = typestore(distro)
    if msgtype not in store.types:
        raise DatasetError(f"{msgtype} has no ROS 2 definition")
    return _convert(message, store.types[msgtype], store)


def _convert(value, cls, store):
    kwargs = {}
    for name, field in cls.__dataclass_fields__.items():
        if name == "__msgtype__":
            continue
        source = getattr(value, name)
        nested = _nested_class(field.type, store)
        if nested is not None:
            kwargs[name] = _convert(source, nested, store)
        elif isinstance(source, list):
            element = _nested_class(_list_element(field.type), store)
            kwargs[name] = [_convert(v, element, store) for v in source] if element is not None else source
        else:
            kwargs[name] = source
    return cls(**kwargs)


def _nested_class(annotation, store):
    name = annotation if isinstance(annotation, str) else getattr(annotation, "__name__", "")
    name = name.strip("'\"")
    for candidate in (name, name.replace("__", "/")):
        if "/" in candidate and candidate in store.types:
            return store.types[candidate]
    return None


def _list_element(annotation) -> str:
    text = annotation if isinstance(annotation, str) else str(annotation)
    return text[text.find("[") + 1: text.rfind("]")] if "[" in text else ""


# --- messages -> records --------------------------------------------------------------------------

def _cov6_to_3(values) -> np.ndarray:
    cov6 = np.asarray(values, dtype=np.float64).reshape(6, 6)
    keep = [0, 1, 5]  # x, y, yaw of (x, y, z, roll, pitch, yaw)
    return cov6[np.ix_(keep, keep)]


_COV36_OF_3X3 = (0, 1, 5, 6, 7, 11, 30, 31, 35)  # (x, y, yaw) rows/columns in (x, y, z, roll, pitch, yaw)


def _cov3_to_6(covariance_3x3) -> np.ndarray:
    return np.asarray(_cov3_to_36(covariance_3x3)).reshape(6, 6)


def _cov3_to_36(covariance_3x3) -> list[float]:
    cov = [0.0] * 36
    for slot, value in zip(_COV36_OF_3X3, np.asarray(covariance_3x3, dtype=np.float64).reshape(9).tolist()):
        cov[slot] = value
    return cov


def _yaw_quat_xyzw(yaw_rad: float) -> tuple[float, float, float, float]:
    """The quaternion of a turn about z, qw >= 0 (as translation_quat_xyzw gives it)."""
    qz, qw = math.sin(0.5 * yaw_rad), math.cos(0.5 * yaw_rad)
    return (0.0, 0.0, -qz, -qw) if qw < 0 else (0.0, 0.0, qz, qw)


def _pose3(pose) -> np.ndarray:
    quat = [pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w]
    if not np.isfinite(quat).all() or np.linalg.norm(quat) < 1e-9:
        raise MalformedMessageError(f"pose quaternion (x,y,z,w) {quat} is not a rotation")
    T = from_xyz_quat_xyzw([pose.position.x, pose.position.y, pose.position.z], np.asarray(quat) / np.linalg.norm(quat))
    return np.array([T[0, 3], T[1, 3], float(yaw_of(T))])


def message_to_record(msgtype: str, message):
    """The project's record of a decoded live message: LidarScan, LaserScan2D, WheelOdometry,
    ImuSample, [StaticTransform], PoseWithCovariance2D, (M, 3) poses of a PoseArray, VelocityCommand."""
    try:
        if msgtype == POSE_COV_STAMPED:
            pose = _pose3(message.pose.pose)
            return PoseWithCovariance2D(stamp_ns(message.header), pose, _cov6_to_3(message.pose.covariance),
                                        message.header.frame_id)
        if msgtype == POSE_ARRAY:
            return np.array([_pose3(p) for p in message.poses]).reshape(-1, 3)
        if msgtype == TWIST:
            command = VelocityCommand(float(message.linear.x), float(message.angular.z))
            if not (np.isfinite(command).all() and np.all(np.abs(command) <= _MAX_COMMAND)):
                raise MalformedMessageError(f"Twist carries an implausible command {tuple(command)}")
            return command
        record = to_record(msgtype, message)
        if not finite_values(record):  # offline the bag readers drop these too
            raise MalformedMessageError(f"{msgtype}: a value not finite (NaN or inf)")
        return record
    except MalformedMessageError:
        raise
    except (DatasetError, ValueError, TypeError, AttributeError, IndexError) as exc:
        raise MalformedMessageError(f"{msgtype}: {exc}") from None


# --- records -> messages ---------------------------------------------------------------------------

class MessageBuilder:
    """Builds ROS 2 messages of the live topics from records and arrays."""

    def __init__(self, distro: str = "humble", lidar_layout: str = "ouster"):
        from datasets.record_messages import RecordMessages

        self.distro = distro
        self._bag = RecordMessages(typestore(distro), False, lidar_layout)
        self.T = self._bag.T

    def record(self, record):
        """(msgtype, message) for a LidarScan, LaserScan2D, WheelOdometry or ImuSample."""
        from datasets.record_messages import MESSAGE_OF

        kind = MESSAGE_OF.get(type(record))
        if kind is None:
            raise DatasetError(f"no live message for a {type(record).__name__}")
        return kind[0], getattr(self._bag, kind[1])(record)

    def tf(self, transforms: list[StaticTransform], stamp_ns: int):
        return self._bag.tf(transforms, stamp_ns)

    def _pose(self, pose_xyyaw) -> Any:
        x, y, yaw = (float(v) for v in pose_xyyaw)
        return self._bag.pose(se2(x, y, yaw))

    def pose_with_covariance(self, stamp_ns: int, frame: str, pose_xyyaw, covariance_3x3):
        T = self.T
        return T[POSE_COV_STAMPED](header=self._bag.header(stamp_ns, frame), pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=self._pose(pose_xyyaw), covariance=_cov3_to_6(covariance_3x3).reshape(36)))

    def pose_with_covariance_cdr(self, stamp_ns: int, frame: str, pose_xyyaw, covariance_3x3) -> bytes:
        """The CDR bytes of `pose_with_covariance`, laid out directly (the localiser publishes one
        per scan: building and serialising the message objects costs ~0.5 ms)."""
        from datasets.cdr_fast import pose_with_covariance_stamped_to_cdr

        x, y, yaw = (float(v) for v in pose_xyyaw)
        return pose_with_covariance_stamped_to_cdr(stamp_ns, frame, (x, y, 0.0), _yaw_quat_xyzw(yaw),
                                                   _cov3_to_36(covariance_3x3))

    def pose_array(self, stamp_ns: int, frame: str, poses_xyyaw: np.ndarray):
        """poses_xyyaw : (M, 3). Built without a per-pose Python transform: quaternions in one pass."""
        poses = np.asarray(poses_xyyaw, dtype=np.float64).reshape(-1, 3)
        half = poses[:, 2] / 2
        qz, qw = np.sin(half), np.cos(half)
        T = self.T
        Point, Quaternion, Pose = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Pose"]
        items = [Pose(position=Point(x=x, y=y, z=0.0), orientation=Quaternion(x=0.0, y=0.0, z=z, w=w))
                 for x, y, z, w in zip(poses[:, 0].tolist(), poses[:, 1].tolist(), qz.tolist(), qw.tolist())]
        return T[POSE_ARRAY](header=self._bag.header(stamp_ns, frame), poses=items)

    def pose_array_cdr(self, stamp_ns: int, frame: str, poses_xyyaw: np.ndarray) -> bytes:
        """The CDR bytes of `pose_array` (what `encode` gives, to the byte), without its objects."""
        from datasets.cdr_fast import pose_array_to_cdr

        return pose_array_to_cdr(stamp_ns, frame, poses_xyyaw)

    def twist(self, v_mps: float, omega_radps: float):
        return self.T[TWIST](linear=self._bag.vector3((v_mps, 0.0, 0.0)), angular=self._bag.vector3((0.0, 0.0, omega_radps)))

    def transform(self, parent: str, child: str, pose_xyyaw, stamp_ns: int):
        """TFMessage with one planar transform `parent -> child` (e.g. map -> odom)."""
        x, y, yaw = (float(v) for v in pose_xyyaw)
        return self._bag.tf([StaticTransform(parent, child, se2(x, y, yaw))], stamp_ns)

    def transform_cdr(self, parent: str, child: str, pose_xyyaw, stamp_ns: int) -> bytes:
        """The CDR bytes of `transform`, laid out directly."""
        from datasets.cdr_fast import tf_message_to_cdr

        x, y, yaw = (float(v) for v in pose_xyyaw)
        return tf_message_to_cdr(stamp_ns, [(parent, child, (x, y, 0.0), _yaw_quat_xyzw(yaw))])


def warm_up(msgtypes, distro: str = "humble") -> None:
    """Decode and convert one small message of each of `msgtypes`: the first of a type generates
    rosbags' deserialiser and loads the converters' compiled kernels (~1.5 s for a PointCloud2,
    ~80 ms for an Odometry), which would otherwise fall on the first real message."""
    from datasets.records import ImuSample, LaserScan2D, LidarScan, WheelOdometry

    builder = MessageBuilder(distro)
    zeros = np.zeros(3)
    samples = {
        POINTCLOUD2: lambda: builder.record(LidarScan(0, np.ones((4, 3)), np.arange(4, dtype=np.int64), "warm_up"))[1],
        LASERSCAN: lambda: builder.record(LaserScan2D(0, -np.pi, np.pi / 2, np.ones(4), 0.1, 10.0, "warm_up"))[1],
        ODOMETRY: lambda: builder.record(WheelOdometry(0, np.eye(4), zeros, zeros))[1],
        TFMESSAGE: lambda: builder.transform("map", "odom", zeros, 0),
        POSE_COV_STAMPED: lambda: builder.pose_with_covariance(0, "map", zeros, np.eye(3)),
        POSE_ARRAY: lambda: builder.pose_array(0, "map", np.zeros((2, 3))),
        TWIST: lambda: builder.twist(0.0, 0.0),
        IMU: lambda: builder.record(ImuSample(0, zeros, np.array([0.0, 0.0, 9.81])))[1],
    }
    for msgtype in msgtypes:
        message_to_record(msgtype, decode(msgtype, encode(msgtype, samples[msgtype](), distro), distro))


__all__ = ["MalformedMessageError", "PoseWithCovariance2D", "VelocityCommand", "MessageBuilder", "decode", "encode",
           "message_to_record", "ros1_to_ros2", "type_hash", "typestore", "warm_up"]
