"""Decode sensor_msgs/PointCloud2 into `LidarScan` records without per-point Python.

The message's own `fields`, offsets, `point_step`, `row_step` and `is_bigendian` become one numpy
structured dtype viewed straight onto the byte buffer. Per-point time is normalised to absolute
nanoseconds from whichever convention the driver used:

- `t`           uint32 ns after the header stamp (Ouster)
- `time`        float32 s after the header stamp (Velodyne, LIO-SAM style)
- `timestamp`   float64 absolute s (RoboSense, Hesai)
- `offset_time` uint32 ns after the header stamp (Livox)

Whether the values are relative or absolute, and their unit, is checked against the header stamp
rather than trusted from the name alone. Without a time field the scan is not deskewable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datasets.errors import DatasetError
from datasets.header import frame_name, stamp_ns
from datasets.numba_cache import njit
from datasets.point_fields import point_dtype
from datasets.records import LidarScan

TYPE_NAMES = {1: "int8", 2: "uint8", 3: "int16", 4: "uint16", 5: "int32", 6: "uint32", 7: "float32", 8: "float64"}

# Time field names by preference, with the convention their drivers use.
TIME_FIELDS = ("t", "time", "timestamp", "offset_time", "time_stamp", "ts")
_ABSOLUTE_BY_NAME = {"timestamp", "time_stamp"}
# A time value counts as "near" a reference when within this many seconds of it: wider than any
# scan period, far narrower than the gap between epoch stamps and offsets.
_NEAR_S = 30.0
_INTENSITY_FIELDS = ("intensity", "reflectivity", "i")
_RING_FIELDS = ("ring", "line", "channel", "laser_id")


@dataclass(frozen=True)
class TimeField:
    """How a cloud stamps its points: field name, datatype, unit and reference.

    relative : offsets from the header stamp (True) or absolute stamps (False).
    scale_s : seconds per unit of the stored value (1e-9 for nanoseconds).
    """

    name: str
    datatype: str
    scale_s: float
    relative: bool

    @property
    def unit(self) -> str:
        return {1.0: "s", 1e-3: "ms", 1e-6: "us", 1e-9: "ns"}.get(self.scale_s, f"{self.scale_s:g} s")

    @property
    def convention(self) -> str:
        """e.g. 'uint32 ns relative to the header stamp' or 'float64 s absolute'."""
        ref = "relative to the header stamp" if self.relative else "absolute"
        return f"{self.datatype} {self.unit} {ref}"


def _field_key(msg) -> tuple:
    return tuple((f.name, int(f.offset), int(f.datatype), int(f.count)) for f in msg.fields)


def cloud_dtype(msg) -> np.dtype:
    """The structured dtype of one point (itemsize = point_step), from the message's fields."""
    return point_dtype(_field_key(msg), int(msg.point_step), bool(msg.is_bigendian))


def structured_points(msg) -> np.ndarray:
    """(height * width,) structured array viewing the message's bytes (row_step padding skipped)."""
    height, width = int(msg.height), int(msg.width)
    point_step, row_step = int(msg.point_step), int(msg.row_step)
    dtype = cloud_dtype(msg)
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if width == 0 or height == 0:
        return np.zeros(0, dtype=dtype)
    if row_step < width * point_step:
        raise DatasetError(f"PointCloud2 row_step {row_step} is shorter than width {width} x point_step {point_step}")
    needed = (height - 1) * row_step + width * point_step
    if data.shape[0] < needed:
        raise DatasetError(f"PointCloud2 carries {data.shape[0]} bytes, its {height}x{width} points need {needed}")
    grid = np.ndarray((height, width), dtype=dtype, buffer=data, strides=(row_step, point_step))
    return grid.reshape(-1) if row_step == width * point_step else grid.copy().reshape(-1)


def field_names(msg) -> list[str]:
    return [f.name for f in msg.fields]


def _first(names, candidates) -> str | None:
    for name in candidates:
        if name in names:
            return name
    return None


def _classify(name: str, datatype: int, values: np.ndarray, header_s: float) -> tuple[float, bool] | None:
    """(scale_s, relative) that puts the sampled values near the header stamp or near zero.

    The datatype's usual unit (ns for integers, s for floats) may give offsets or absolute stamps;
    other units are accepted only where they land on the header stamp (e.g. float64 absolute ns),
    since scaling any value down would make it look like a small offset.
    """
    integer = datatype <= 6
    scales = (1e-9, 1e-6, 1e-3, 1.0) if integer else (1.0, 1e-9, 1e-6, 1e-3)
    prefer_absolute = name in _ABSOLUTE_BY_NAME
    mid = float(np.median(values)) if values.size else 0.0
    for k, scale in enumerate(scales):
        near_header = abs(mid * scale - header_s) < _NEAR_S
        near_zero = k == 0 and abs(mid * scale) < _NEAR_S
        if near_header and near_zero:  # header close to 0 (simulated time): trust the name
            return scale, not prefer_absolute
        if near_header:
            return scale, False
        if near_zero:
            return scale, True
    return None


def detect_time_field(msg, points: np.ndarray | None = None) -> TimeField | None:
    """The per-point time field and its convention, or None when the cloud has none usable."""
    types = {f.name: int(f.datatype) for f in msg.fields}
    name = _first(types, TIME_FIELDS)
    if name is None:
        return None
    if points is None:
        points = structured_points(msg)
    values = points[name]
    if values.ndim > 1:
        return None
    sample = values[:: max(1, values.shape[0] // 256)].astype(np.float64)
    sample = sample[np.isfinite(sample)]
    found = _classify(name, types[name], sample, stamp_ns(msg.header) / 1e9)
    if found is None:
        return None
    return TimeField(name, TYPE_NAMES[types[name]], found[0], found[1])


def _stamps_ns(values: np.ndarray, field: TimeField, header_ns: int) -> np.ndarray:
    if field.relative:
        if field.scale_s == 1e-9 and values.dtype.kind in "iu":
            return values.astype(np.int64) + header_ns
        return np.round(values.astype(np.float64) * (field.scale_s * 1e9)).astype(np.int64) + header_ns
    if values.dtype.kind in "iu" and field.scale_s == 1e-9:
        return values.astype(np.int64)
    # Absolute floats: subtract whole seconds first so the product keeps its precision.
    base_s = header_ns // 1_000_000_000
    scaled = values.astype(np.float64) * field.scale_s - base_s
    return np.round(scaled * 1e9).astype(np.int64) + base_s * 1_000_000_000


@njit(nogil=True)
def _returns(points):
    """(N,) bool: the points (N, 3) whose coordinates are finite (their float64 sum is) and
    which are not the origin. One compiled pass instead of a dozen array passes."""
    keep = np.empty(points.shape[0], np.bool_)
    for i in range(points.shape[0]):
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        keep[i] = np.isfinite(x + y + z) and (x != 0 or y != 0 or z != 0)
    return keep


def decode_pointcloud2(msg) -> LidarScan:
    """PointCloud2 message -> LidarScan (points (N, 3) float64, absolute per-point stamps).

    Points that are not finite, or exactly at the origin (the no-return marker of several drivers),
    are dropped with one mask shared by points, stamps, intensity and ring.
    """
    names = {f.name for f in msg.fields}
    missing = [a for a in ("x", "y", "z") if a not in names]
    if missing:
        raise DatasetError(f"PointCloud2 has no '{missing[0]}' field (fields: {', '.join(field_names(msg))})")
    cloud = structured_points(msg)
    header_ns = stamp_ns(msg.header)
    n = cloud.shape[0]
    points = np.empty((n, 3))
    points[:, 0], points[:, 1], points[:, 2] = cloud["x"], cloud["y"], cloud["z"]
    keep = _returns(points)

    field = detect_time_field(msg, cloud)
    if field is not None:
        values = cloud[field.name]
        if values.dtype.kind == "f":
            finite = np.isfinite(values)
            if not finite.all():
                keep &= finite
                values = np.where(finite, values, 0.0)
        stamps = _stamps_ns(values, field, header_ns)
    else:
        stamps = np.full(n, header_ns, dtype=np.int64)

    intensity_name = _first(names, _INTENSITY_FIELDS)
    ring_name = _first(names, _RING_FIELDS)
    intensity = cloud[intensity_name] if intensity_name and cloud[intensity_name].ndim == 1 else None
    ring = cloud[ring_name] if ring_name and cloud[ring_name].ndim == 1 else None
    if not keep.all():
        points, stamps = points[keep], stamps[keep]
        intensity = intensity[keep] if intensity is not None else None
        ring = ring[keep] if ring is not None else None
    return LidarScan(
        stamp_ns=header_ns, points=points, point_stamps_ns=stamps, frame=frame_name(msg.header.frame_id),
        deskewable=field is not None, intensity=intensity, ring=ring,
    )
