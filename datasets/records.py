"""The records every package exchanges: small, immutable, numpy inside.

Time contract: integer nanoseconds. `stamp_ns` is the message's `header.stamp`. A LiDAR scan's
`point_stamps_ns` are absolute, normalised by the reader from the vendor's convention. Float
seconds appear only inside numeric kernels.

Frames follow REP-103/105 (x forward, y left, z up). `T_a_b` (4x4) maps points from frame b into
frame a.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def _frozen(array, dtype, shape=None) -> np.ndarray:
    out = np.array(array, dtype=dtype, copy=True)
    if shape is not None and out.shape[-len(shape):] != shape:
        raise ValueError(f"expected trailing shape {shape}, got {out.shape}")
    out.setflags(write=False)
    return out


def _adopted(array, dtype, shape: tuple) -> np.ndarray:
    """`array` itself, checked: already `dtype`, of `shape` (-1 for any length), C-contiguous and
    owning its data (a view's base would stay writable)."""
    if not (isinstance(array, np.ndarray) and array.dtype == dtype and array.flags.c_contiguous
            and array.flags.owndata):
        raise ValueError(f"adopt takes C-contiguous {np.dtype(dtype)} arrays that own their data")
    if array.ndim != len(shape) or any(want not in (-1, got) for want, got in zip(shape, array.shape)):
        raise ValueError(f"expected shape {shape}, got {array.shape}")
    return array


@dataclass(frozen=True)
class ImuSample:
    """One 6-axis IMU sample in the IMU frame: `gyro` (3,) rad/s, `accel` (3,) m/s^2 specific force
    (REP-145: about +9.81 along +z at rest)."""

    stamp_ns: int
    gyro: np.ndarray
    accel: np.ndarray
    frame: str = "imu_link"

    def __post_init__(self):
        object.__setattr__(self, "gyro", _frozen(self.gyro, np.float64, (3,)))
        object.__setattr__(self, "accel", _frozen(self.accel, np.float64, (3,)))


@dataclass(frozen=True)
class LidarScan:
    """One 3D LiDAR sweep in the sensor frame.

    points : (N, 3) float64 metres.  point_stamps_ns : (N,) int64 absolute.
    deskewable : False when the message carried no per-point time (then all stamps equal
    `stamp_ns`).  intensity : (N,) float32 or None.  ring : (N,) uint16 beam index or None.
    """

    stamp_ns: int
    points: np.ndarray
    point_stamps_ns: np.ndarray
    frame: str = "lidar_link"
    deskewable: bool = True
    intensity: np.ndarray | None = None
    ring: np.ndarray | None = None

    def __post_init__(self):
        points = _frozen(self.points, np.float64).reshape(-1, 3)
        object.__setattr__(self, "points", points)
        stamps = _frozen(self.point_stamps_ns, np.int64).reshape(-1)
        if stamps.shape[0] != points.shape[0]:
            raise ValueError("points and point_stamps_ns differ in length")
        object.__setattr__(self, "point_stamps_ns", stamps)
        if self.intensity is not None:
            object.__setattr__(self, "intensity", _frozen(self.intensity, np.float32).reshape(-1))
        if self.ring is not None:
            object.__setattr__(self, "ring", _frozen(self.ring, np.uint16).reshape(-1))

    def __len__(self) -> int:
        return self.points.shape[0]


@dataclass(frozen=True)
class LaserScan2D:
    """A planar scan (sensor_msgs/LaserScan). ranges_m : (N,) float64, NaN/inf where no return."""

    stamp_ns: int
    angle_min_rad: float
    angle_increment_rad: float
    ranges_m: np.ndarray
    range_min_m: float
    range_max_m: float
    frame: str = "laser"
    intensities: np.ndarray | None = None
    time_increment_s: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "ranges_m", _frozen(self.ranges_m, np.float64).reshape(-1))
        if self.intensities is not None:
            object.__setattr__(self, "intensities", _frozen(self.intensities, np.float32).reshape(-1))

    @property
    def angles_rad(self) -> np.ndarray:
        """(N,) beam angles in the sensor frame."""
        return self.angle_min_rad + self.angle_increment_rad * np.arange(self.ranges_m.shape[0])

    def valid_mask(self) -> np.ndarray:
        """(N,) beams with a return inside [range_min, range_max]."""
        r = self.ranges_m
        return np.isfinite(r) & (r >= self.range_min_m) & (r <= self.range_max_m)

    def points_xy(self) -> np.ndarray:
        """(M, 2) endpoints of the valid beams in the sensor frame."""
        mask = self.valid_mask()
        a, r = self.angles_rad[mask], self.ranges_m[mask]
        return np.column_stack([r * np.cos(a), r * np.sin(a)])


@dataclass(frozen=True)
class WheelOdometry:
    """nav_msgs/Odometry: `T_odom_base` (4x4) and the body twist (3,) + (3,) in the child frame."""

    stamp_ns: int
    T_odom_base: np.ndarray
    linear_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    angular_radps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frame: str = "odom"
    child_frame: str = "base_link"

    def __post_init__(self):
        object.__setattr__(self, "T_odom_base", _frozen(self.T_odom_base, np.float64, (4, 4)))
        object.__setattr__(self, "linear_mps", _frozen(self.linear_mps, np.float64, (3,)))
        object.__setattr__(self, "angular_radps", _frozen(self.angular_radps, np.float64, (3,)))


@dataclass(frozen=True)
class PoseStamped:
    """geometry_msgs/PoseStamped: `T_frame_body` (4x4)."""

    stamp_ns: int
    T: np.ndarray
    frame: str = "map"

    def __post_init__(self):
        object.__setattr__(self, "T", _frozen(self.T, np.float64, (4, 4)))


@dataclass(frozen=True)
class GnssFix:
    """sensor_msgs/NavSatFix: WGS84 degrees and metres, covariance (3, 3) ENU m^2."""

    stamp_ns: int
    latitude_deg: float
    longitude_deg: float
    altitude_m: float
    covariance: np.ndarray = field(default_factory=lambda: np.eye(3))
    frame: str = "gnss_link"

    def __post_init__(self):
        object.__setattr__(self, "covariance", _frozen(self.covariance, np.float64, (3, 3)))


@dataclass(frozen=True)
class StaticTransform:
    """One edge of the static TF tree: `T_parent_child` (4x4)."""

    parent: str
    child: str
    T_parent_child: np.ndarray

    def __post_init__(self):
        object.__setattr__(self, "T_parent_child", _frozen(self.T_parent_child, np.float64, (4, 4)))


@dataclass(frozen=True)
class Trajectory:
    """A timed sequence of poses `T_frame_body`: where the `body` frame (base_link, lidar_link...)
    is in the fixed `frame` (odom, map...). stamps_ns : (N,) int64 ascending.  poses : (N, 4, 4)."""

    stamps_ns: np.ndarray
    poses: np.ndarray
    frame: str = "odom"
    body: str = "base_link"

    def __post_init__(self):
        self._hold(_frozen(self.stamps_ns, np.int64).reshape(-1), _frozen(self.poses, np.float64).reshape(-1, 4, 4))

    @classmethod
    def adopt(cls, stamps_ns: np.ndarray, poses: np.ndarray, frame: str = "odom",
              body: str = "base_link") -> "Trajectory":
        """A Trajectory holding `stamps_ns` (N,) int64 and `poses` (N, 4, 4) float64 themselves,
        without the copy the constructor makes (at 200 Hz the poses are 92 MB an hour). Each must be
        C-contiguous and own its data; both become read-only. The caller hands them over: it keeps
        no writable view of them."""
        stamps, held = _adopted(stamps_ns, np.int64, (-1,)), _adopted(poses, np.float64, (-1, 4, 4))
        trajectory = object.__new__(cls)
        object.__setattr__(trajectory, "frame", frame)
        object.__setattr__(trajectory, "body", body)
        trajectory._hold(stamps, held)  # checked before the caller's arrays turn read-only
        stamps.setflags(write=False)
        held.setflags(write=False)
        return trajectory

    def _hold(self, stamps: np.ndarray, poses: np.ndarray) -> None:
        if stamps.shape[0] != poses.shape[0]:
            raise ValueError("stamps_ns and poses differ in length")
        object.__setattr__(self, "stamps_ns", stamps)
        object.__setattr__(self, "poses", poses)

    def __len__(self) -> int:
        return self.stamps_ns.shape[0]

    @property
    def positions_xyz(self) -> np.ndarray:
        """(N, 3) translations."""
        return self.poses[:, :3, 3]

    @property
    def length_m(self) -> float:
        """Path length along the positions."""
        return float(np.linalg.norm(np.diff(self.positions_xyz, axis=0), axis=1).sum())


@dataclass(frozen=True)
class OccupancyGrid:
    """A 2D occupancy grid in the ROS nav_msgs/OccupancyGrid convention.

    data : (H, W) int8, -1 unknown, 0 free .. 100 occupied. Row 0 is the lowest y (the
    origin cell), columns grow with x: `data[row, col]`, the cell whose lower-left corner is
    `origin_xy + resolution_m * (col, row)`. Map files store rows the other way up; only the
    map-file I/O flips them.
    """

    data: np.ndarray
    resolution_m: float
    origin_xy: tuple[float, float] = (0.0, 0.0)
    frame: str = "map"

    UNKNOWN = -1
    FREE = 0
    OCCUPIED = 100

    def __post_init__(self):
        data = _frozen(self.data, np.int8)
        if data.ndim != 2:
            raise ValueError(f"grid data must be 2D, got shape {data.shape}")
        if not self.resolution_m > 0:
            raise ValueError(f"resolution must be positive, got {self.resolution_m}")
        object.__setattr__(self, "data", data)
        object.__setattr__(self, "origin_xy", (float(self.origin_xy[0]), float(self.origin_xy[1])))

    @property
    def shape(self) -> tuple[int, int]:
        return self.data.shape

    def world_to_grid(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) metres -> (..., 2) int (row, col); may fall outside the grid."""
        xy = np.asarray(xy, dtype=np.float64)
        with np.errstate(over="ignore"):  # a point 1e308 m away is outside all the same
            col = np.floor((xy[..., 0] - self.origin_xy[0]) / self.resolution_m)
            row = np.floor((xy[..., 1] - self.origin_xy[1]) / self.resolution_m)
        return np.clip(np.stack([row, col], axis=-1), -2.0**62, 2.0**62).astype(np.int64)

    def grid_to_world(self, rc: np.ndarray) -> np.ndarray:
        """(..., 2) (row, col) -> (..., 2) metres at the cell centres."""
        rc = np.asarray(rc, dtype=np.float64)
        x = self.origin_xy[0] + (rc[..., 1] + 0.5) * self.resolution_m
        y = self.origin_xy[1] + (rc[..., 0] + 0.5) * self.resolution_m
        return np.stack([x, y], axis=-1)

    def inside(self, rc: np.ndarray) -> np.ndarray:
        """(...,) whether (row, col) indices lie on the grid."""
        rc = np.asarray(rc)
        h, w = self.data.shape
        return (rc[..., 0] >= 0) & (rc[..., 0] < h) & (rc[..., 1] >= 0) & (rc[..., 1] < w)

    def with_data(self, data: np.ndarray) -> "OccupancyGrid":
        """The same geometry with new cell values."""
        return OccupancyGrid(data, self.resolution_m, self.origin_xy, self.frame)
