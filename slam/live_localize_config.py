"""The settings of `orchard-localize --live` (the filter's own are `localize`, as offline)."""

from __future__ import annotations

from dataclasses import dataclass, field

from slam.config import LocalizeConfig
from slam.errors import SlamError

SCAN_SOURCES = ("auto", "points", "scan")


@dataclass(frozen=True)
class LiveTopics:
    """Topic names (ROS names; keys follow the transport's key style and namespace)."""

    points: str = "points"
    scan: str = "scan"
    odom: str = "odom"
    imu: str = "imu"            # levels the sweeps on the base's tilt (slam.live_levelling)
    tf_static: str = "tf_static"
    initialpose: str = "initialpose"
    amcl_pose: str = "amcl_pose"
    tf: str = "tf"
    particle_cloud: str = "particle_cloud"


@dataclass(frozen=True)
class LiveLocalizeConfig:
    """scan_source : points, scan, or auto (points while they come, else scan).
    particle_cloud_hz : publication rate of the particles (0: never).
    max_extrapolation_s : how far odometry may be extrapolated past its newest pose.
    sensor_timeout_s : silence of the scan source reported as a sensor gap.
    scan_buffer : scans waiting at most (the newest wins)."""

    localize: LocalizeConfig = field(default_factory=LocalizeConfig)
    topics: LiveTopics = field(default_factory=LiveTopics)
    scan_source: str = "auto"
    particle_cloud_hz: float = 2.0
    odometry_window_s: float = 10.0
    # An odometry step implying more than these is a jump (a driver restart), bridged, not motion:
    # above what any platform drives (a car on a highway at 30+ m/s); a restart that moves the
    # origin by metres or turns it still shows.
    odometry_jump_speed_mps: float = 40.0
    odometry_jump_yaw_rate_radps: float = 6.0
    max_extrapolation_s: float = 0.2
    sensor_timeout_s: float = 1.0
    starved_notice_s: float = 10.0      # no scan localised this long after start-up: say what is missing
    scan_buffer: int = 2
    odom_frame: str = "odom"
    picture: bool = False               # localization.png on exit (slow: the exit budget is 2 s)

    def __post_init__(self):
        if self.scan_source not in SCAN_SOURCES:
            raise SlamError(f"scan source must be one of {', '.join(SCAN_SOURCES)}, got '{self.scan_source}'")
        if self.particle_cloud_hz < 0 or self.max_extrapolation_s < 0 or not self.sensor_timeout_s > 0:
            raise SlamError("particle_cloud_hz and max_extrapolation_s must be >= 0, sensor_timeout_s positive")
        if self.scan_buffer < 1 or not self.odometry_window_s > 0:
            raise SlamError("scan_buffer must be >= 1 and odometry_window_s positive")
        if not (self.odometry_jump_speed_mps > 0 and self.odometry_jump_yaw_rate_radps > 0):
            raise SlamError("odometry_jump_speed_mps and odometry_jump_yaw_rate_radps must be positive")
