"""Where the sensors sit on the robot: explicit values, else /tf_static, else a URDF.

Each result names its source, so that a run can say which one it used.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datasets.errors import DatasetError
from datasets.records import StaticTransform
from datasets.tf import TfTree
from datasets.transforms import from_xyz_rpy, parse_pose
from slam.errors import ExtrinsicsError


@dataclass(frozen=True)
class Extrinsic:
    T_base_sensor: np.ndarray  # (4, 4)
    source: str                # "explicit", "config", "/tf_static", "urdf <path>" or "identity (sensor is the base)"


def urdf_tree(path: str | Path) -> TfTree:
    """The fixed joints of a URDF as a static TF tree."""
    path = Path(path)
    if not path.is_file():
        raise ExtrinsicsError(f"URDF not found: {path}")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ExtrinsicsError(f"URDF {path} is not valid XML: {exc}") from None
    edges = []
    for joint in root.iter("joint"):
        if joint.get("type") != "fixed":
            continue
        parent, child, origin = joint.find("parent"), joint.find("child"), joint.find("origin")
        if parent is None or child is None:
            raise ExtrinsicsError(f"URDF {path}: joint '{joint.get('name')}' lacks a parent or child link")
        xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
        rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
        edges.append(StaticTransform(parent.get("link"), child.get("link"), from_xyz_rpy(*xyz, *rpy)))
    return TfTree(edges)


def namespaced_base(base_frame: str, sensor_frame: str, tf: TfTree) -> str:
    """`base_frame`, or the one '<ns>/<base_frame>' of /tf_static joined to `sensor_frame` when the
    bag namespaces its frames (robot1/base_link, robot1/lidar_link) and has no plain `base_frame`."""
    if tf.has(base_frame) or not tf.has(sensor_frame):
        return base_frame
    candidates = [f for f in tf.frames if f.endswith("/" + base_frame) and _joined(tf, f, sensor_frame)]
    return candidates[0] if len(candidates) == 1 else base_frame


def _joined(tf: TfTree, a: str, b: str) -> bool:
    try:
        tf.lookup(a, b)
    except DatasetError:
        return False
    return True


def same_frame(a: str, b: str) -> bool:
    """Whether two frame names denote one frame, one of them perhaps namespaced ('robot1/base_link'
    and 'base_link')."""
    return a == b or a.endswith("/" + b) or b.endswith("/" + a)


def resolve(sensor: str, frame: str, base_frame: str, explicit: np.ndarray | str | None, configured: str | None,
            tf: TfTree, urdf: str | None, config_key: str | None = None) -> Extrinsic:
    """T_base_sensor for the sensor whose messages carry `frame` (a namespaced bag's
    '<ns>/<base_frame>' stands for `base_frame`, `namespaced_base`). config_key : the command's
    config key of a planar laser's mount, named in the error where it has one."""
    base_frame = namespaced_base(base_frame, frame, tf)
    if explicit is not None:
        T = parse_pose(explicit, f"T_base_{sensor}") if isinstance(explicit, str) else np.asarray(explicit, float)
        return Extrinsic(T, "explicit")
    if configured is not None:
        return Extrinsic(parse_pose(configured, f"T_base_{sensor}"), "config")
    if frame == base_frame:
        return Extrinsic(np.eye(4), "identity (sensor is the base)")
    if tf.has(frame) and tf.has(base_frame):
        try:
            return Extrinsic(tf.lookup(base_frame, frame), "/tf_static")
        except DatasetError:
            pass
    if urdf is not None:
        tree = urdf_tree(urdf)
        if tree.has(frame) and tree.has(base_frame):
            return Extrinsic(tree.lookup(base_frame, frame), f"urdf {urdf}")
    known = ", ".join(tf.frames) or "none"
    # a planar laser's mount has no option of its own; orchard-map reads /tf_static or the URDF alone
    laser = f"set {config_key}: 'x,y,z,qx,qy,qz,qw' in a --config file, or provide" if config_key else "provide"
    remedy = laser if sensor == "laser" else f"give --T-base-{sensor}, set it in the config, or provide"
    raise ExtrinsicsError(f"no extrinsic for the {sensor} frame '{frame}' relative to '{base_frame}': {remedy} "
                          f"/tf_static or a URDF (static frames: {known})")


def resolve_scanner(sensor: str, scan_frame: str, base_frame: str, explicit: np.ndarray | str | None,
                    configured: str | None, tf: TfTree, urdf: str | None) -> tuple[str, Extrinsic]:
    """The base frame and T_base_<sensor> for scans (3D LiDAR or planar laser) in `scan_frame`. With
    no extrinsic given, no `base_frame` on /tf_static and no URDF, no robot body is known: the
    scanner's frame is the base."""
    base_frame = namespaced_base(base_frame, scan_frame, tf)
    if explicit is None and configured is None and not tf.has(base_frame) and not urdf:
        base_frame = scan_frame
    return base_frame, resolve(sensor, scan_frame, base_frame, explicit, configured, tf, urdf)


def resolve_lidar(scan_frame: str, base_frame: str, explicit: np.ndarray | str | None, configured: str | None,
                  tf: TfTree, urdf: str | None) -> tuple[str, Extrinsic]:
    """`resolve_scanner` for a 3D LiDAR."""
    return resolve_scanner("lidar", scan_frame, base_frame, explicit, configured, tf, urdf)


@dataclass(frozen=True)
class SensorCalibration:
    """What `orchard-calibrate` wrote: T_lidar_imu (4, 4) and the IMU clock offset (s, added to IMU stamps)."""

    T_lidar_imu: np.ndarray
    time_offset_s: float
    source: str
    lidar_frame: str | None = None  # the frame T_lidar_imu is in (its `frames: lidar`), when the file says
    imu_frame: str | None = None    # the IMU frame it calibrated (its `frames: imu`), when the file says


def read_calibration(path: str | Path) -> SensorCalibration:
    """calibration.yaml (`T_lidar_imu: {xyz, q_xyzw}`, `time_offset_s`) -> SensorCalibration."""
    import yaml

    from datasets.transforms import from_xyz_quat_xyzw

    path = Path(path)
    if not path.is_file():
        raise ExtrinsicsError(f"calibration file not found: {path}")
    try:
        doc = yaml.safe_load(path.read_text()) or {}
        pose = doc["T_lidar_imu"]
        xyz = np.asarray(pose["xyz"], float).reshape(3)
        quat = np.asarray(pose["q_xyzw"], float).reshape(4)
        offset = doc.get("time_offset_s")
        offset = None if offset is None else float(offset)
    except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError):
        raise ExtrinsicsError(f"{path}: not a calibration file (needs T_lidar_imu: {{xyz: [3], q_xyzw: [4]}} and time_offset_s)") from None
    if offset is None:  # a missing (or misspelt) offset read as 0 s would shift every IMU sample unseen
        raise ExtrinsicsError(f"{path}: no time_offset_s (the IMU clock offset in s, added to IMU stamps; "
                              "write 0.0 where the clocks agree)")
    if not np.isfinite(offset):
        raise ExtrinsicsError(f"{path}: time_offset_s must be a finite number of seconds, got {offset}")
    if not np.isfinite(xyz).all():
        raise ExtrinsicsError(f"{path}: T_lidar_imu xyz must be three finite numbers (m), got {xyz.tolist()}")
    norm = float(np.linalg.norm(quat))
    if not np.isfinite(norm) or abs(norm - 1.0) > 1e-3:
        raise ExtrinsicsError(f"{path}: T_lidar_imu q_xyzw must be a unit quaternion and all values finite")
    return SensorCalibration(from_xyz_quat_xyzw(xyz, quat / norm), offset, f"calibration {path}",
                             _named_frame(doc, "lidar"), _named_frame(doc, "imu"))


def _named_frame(doc: dict, sensor: str) -> str | None:
    """The frame a calibration file names for `sensor` under `frames:`, if any."""
    frames = doc.get("frames")
    frame = frames.get(sensor) if isinstance(frames, dict) else None
    return frame if isinstance(frame, str) and frame else None


def T_base_calibration_frame(calibration: SensorCalibration, scan_frame: str, base: str,
                             T_base_lidar: np.ndarray, imu_frame: str | None = None) -> np.ndarray:
    """(4, 4) T_base_<the frame the calibration's IMU pose is in>. orchard-calibrate against given
    poses of base_link writes the IMU's pose in base_link under T_lidar_imu (its `frames: lidar`
    names it): composed with the LiDAR's mount it would be off by that mount without a word.
    imu_frame: the frame of the bag's IMU messages, refused when the file calibrated another."""
    if imu_frame is not None and calibration.imu_frame is not None and not same_frame(calibration.imu_frame, imu_frame):
        raise ExtrinsicsError(f"{calibration.source} calibrates the IMU frame '{calibration.imu_frame}', but this "
                              f"bag's IMU is '{imu_frame}': a calibration of another sensor setup?")
    frame = calibration.lidar_frame
    if frame is None or frame == scan_frame:
        return T_base_lidar
    if frame == base:
        return np.eye(4)
    raise ExtrinsicsError(f"{calibration.source} gives the IMU's pose in '{frame}', but this bag's LiDAR is "
                          f"'{scan_frame}' on '{base}': a calibration of another sensor setup?")
