"""Settings of the orchard simulator; the defaults document the simulated system.

Sources of the sensor defaults:
- LiDAR: RoboSense RS-LiDAR-16 user manual: 16 lasers at -15..+15 deg in 2 deg steps, 10 Hz,
  0.2 deg horizontal resolution at 10 Hz (1800 firings per revolution), range 0.4..150 m,
  accuracy +-3 cm (typical), so a 1-sigma range noise of 0.02 m.
- IMU: WT901C-class consumer MEMS (MPU-9250/ICM-42605 silicon). Datasheet noise densities
  (about 0.01 deg/s/sqrt(Hz), 300 ug/sqrt(Hz)) are for a still part on a bench; on a moving field
  robot vibration and quantisation raise the effective white noise, and LIO systems are tuned to
  roughly 10x the datasheet, so the defaults take gyro 0.005 rad/s/sqrt(Hz) and accel
  0.02 m/s^2/sqrt(Hz), with bias random walks typical of this class.
- Robot: the paper's skid-steer chassis (cruise 0.8 m/s; braking 0.46 s and start-up 0.64 s from
  0.8 m/s give about 1.7 and 1.25 m/s^2); footprint 1.0 m x 0.75 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from datasets.config import require

# datasets.record_messages.LIDAR_LAYOUTS' names, spelled out: importing the builders here would load scipy
LIDAR_LAYOUT_NAMES = ("robosense", "velodyne", "ouster", "livox", "xyzi")

SCENARIOS = ("orchard-rows", "waypoints", "calibration", "obstacles")
BAG_FORMATS = ("ros1", "ros2")
# One sweep of the default 10 Hz LiDAR; the motion's quintic spline needs six of the drive's 100 Hz
# states, so shorter runs fail inside scipy, and an infinite one never ends.
MIN_DURATION_S = 0.1
GROUND_MARGIN_M = 12.0  # ground beyond the fence, so far beams still hit something
MAX_MESH_VERTICES = 4_000_000  # a 2.5 cm mesh over a 50 x 50 m ground: ~200 MB of vertices and triangles


@dataclass
class GroundConfig:
    """Height field: a gentle plane + long undulations + small random bumps (metres)."""

    slope_x: float = 0.01                 # rise per metre along x
    slope_y: float = -0.005
    undulation_amplitude_m: float = 0.15  # sum of a few long sine waves
    undulation_wavelength_m: float = 18.0
    bump_count_per_100m2: float = 6.0     # the paper's "minor surface fluctuations"
    bump_height_m: float = 0.05
    bump_radius_m: float = 0.5
    hill_height_m: float = 0.0            # one smooth hill (calibration: turns on slopes)
    hill_radius_m: float = 6.0
    hill_xy: tuple[float, float] = (0.0, 0.0)
    mesh_resolution_m: float = 0.2

    def __post_init__(self):
        require(self.mesh_resolution_m > 0, "mesh_resolution_m must be positive")
        require(self.undulation_wavelength_m > 0, "undulation_wavelength_m must be positive")
        require(self.bump_radius_m > 0 and self.hill_radius_m > 0, "bump/hill radius must be positive")
        require(self.bump_count_per_100m2 >= 0, "bump_count_per_100m2 must be >= 0")


@dataclass
class ObstacleConfig:
    """A placed static obstacle. kind: box (size = x, y, z extents), cylinder (size[0] = radius,
    size[2] = height) or person (a 0.25 m radius, 1.75 m cylinder). temporary: not in the
    ground-truth map (something that appeared after the map was built)."""

    kind: str = "box"
    xy: tuple[float, float] = (0.0, 0.0)
    size: tuple[float, float, float] = (0.5, 0.5, 1.0)
    yaw_rad: float = 0.0
    temporary: bool = False

    def __post_init__(self):
        require(self.kind in ("box", "cylinder", "person"), f"obstacle kind must be box, cylinder or person, got '{self.kind}'")
        require(all(s > 0 for s in self.size), "obstacle size entries must be positive")


@dataclass
class WorldConfig:
    """An orchard block of parallel rows along x, with a headland all round."""

    rows: int = 5
    row_length_m: float = 30.0
    row_spacing_m: float = 4.0
    tree_spacing_m: float = 2.5
    tree_position_jitter_m: float = 0.1
    missing_tree_probability: float = 0.08
    trunk_radius_m: tuple[float, float] = (0.05, 0.15)
    trunk_height_m: tuple[float, float] = (1.6, 2.2)   # to where the canopy starts (above the band)
    canopy_radius_along_m: tuple[float, float] = (0.8, 1.3)
    canopy_radius_across_m: tuple[float, float] = (0.6, 0.95)
    canopy_height_m: tuple[float, float] = (1.2, 2.0)
    canopy_low_branch_probability: float = 0.3   # a lobe hanging down into the obstacle band
    canopy_lobes: int = 4
    post_height_m: float = 1.8
    post_size_m: float = 0.1
    headland_m: float = 8.0
    fence: bool = True
    fence_height_m: float = 1.2
    buildings: int = 1
    origin_xy: tuple[float, float] = (0.0, 0.0)  # first tree of the first row
    ground: GroundConfig = field(default_factory=GroundConfig)
    obstacles: list[ObstacleConfig] = field(default_factory=list)

    def __post_init__(self):
        require(self.rows >= 1, "rows must be >= 1")
        require(self.row_length_m > 0 and self.row_spacing_m > 0 and self.tree_spacing_m > 0,
                "row_length_m, row_spacing_m and tree_spacing_m must be positive")
        require(0 <= self.missing_tree_probability < 1, "missing_tree_probability must be in [0, 1)")
        require(0 < self.trunk_radius_m[0] <= self.trunk_radius_m[1], "trunk_radius_m must be (min, max) > 0")
        require(self.headland_m >= 2.0, "headland_m must be >= 2 m (the robot turns there)")
        require(self.canopy_lobes >= 1, "canopy_lobes must be >= 1")
        _check_mesh_size(self.ground.mesh_resolution_m, self.ground_bounds_xy())

    def ground_bounds_xy(self) -> tuple[float, float, float, float]:
        """(x0, y0, x1, y1) m of the ground: the fence (the headland round the rows) plus a margin."""
        (ox, oy), h, m = self.origin_xy, self.headland_m, GROUND_MARGIN_M
        last_row_y = oy + self.row_spacing_m * (self.rows - 1)
        return ox - h - m, oy - h - m, ox + self.row_length_m + h + m, last_row_y + h + m


def _check_mesh_size(res_m: float, bounds_xy) -> None:
    # Checked with the settings: the mesh is built in each ray-casting process, where running out
    # of memory would end the run with a traceback.
    x0, y0, x1, y1 = bounds_xy
    nx, ny = math.ceil((x1 - x0) / res_m) + 1, math.ceil((y1 - y0) / res_m) + 1
    coarsest = math.ceil(1000 * math.sqrt((x1 - x0) * (y1 - y0) / MAX_MESH_VERTICES)) / 1000
    require(nx * ny <= MAX_MESH_VERTICES,
            f"ground.mesh_resolution_m {res_m:g} makes a {nx} x {ny} ground mesh over the {x1 - x0:g} x "
            f"{y1 - y0:g} m ground ({float(nx) * ny:.2g} vertices, at most {MAX_MESH_VERTICES:,}): use "
            f"{coarsest:g} m or coarser")


@dataclass
class RobotConfig:
    """Skid-steer plant. base_link is the footprint centre on the ground, x forward."""

    track_width_m: float = 0.62
    footprint_length_m: float = 1.0
    footprint_width_m: float = 0.75
    max_speed_mps: float = 0.8
    max_yaw_rate_radps: float = 1.2
    max_accel_mps2: float = 1.25   # start-up 0.64 s from 0.8 m/s
    max_decel_mps2: float = 1.7    # braking 0.46 s
    max_yaw_accel_radps2: float = 2.5
    wheel_time_constant_s: float = 0.08  # motor + drive lag: smooth, physical velocity
    turn_slip: float = 0.25        # skid-steer yaw rate = wheel yaw rate * (1 - turn_slip)
    longitudinal_slip: float = 0.02
    slip_noise: float = 0.02       # slow random variation of both slips (relative)
    lateral_slip_per_slope: float = 0.05  # sideways creep (m/s) per unit cross slope at speed
    plant_rate_hz: float = 1000.0

    def __post_init__(self):
        require(self.track_width_m > 0, "track_width_m must be positive")
        require(self.max_speed_mps > 0 and self.max_yaw_rate_radps > 0, "speed limits must be positive")
        require(self.max_accel_mps2 > 0 and self.max_decel_mps2 > 0 and self.max_yaw_accel_radps2 > 0,
                "acceleration limits must be positive")
        require(0 <= self.turn_slip < 1 and 0 <= self.longitudinal_slip < 1, "slips must be in [0, 1)")
        require(self.plant_rate_hz >= 100, "plant_rate_hz must be >= 100")


@dataclass
class TrajectoryConfig:
    """What the robot drives. kind: lawnmower, waypoints, excitation."""

    kind: str = "lawnmower"
    cruise_speed_mps: float = 0.8
    turn_speed_mps: float = 0.4
    lookahead_m: float = 1.2
    waypoints_xy: list[tuple[float, float]] = field(default_factory=list)  # empty: a default tour
    stop_s: float = 5.0
    start_xy: tuple[float, float] | None = None  # None: the scenario's
    start_yaw_rad: float = 0.0
    excitation_loops: int = 3

    def __post_init__(self):
        require(self.kind in ("lawnmower", "waypoints", "excitation"),
                f"trajectory kind must be lawnmower, waypoints or excitation, got '{self.kind}'")
        require(self.cruise_speed_mps > 0 and self.turn_speed_mps > 0, "speeds must be positive")
        require(self.lookahead_m > 0, "lookahead_m must be positive")
        # the start pose is the path's own unless start_xy is given; the excitation drive always
        # starts beside its hill: a start the drive would not take is refused, not ignored
        require(self.kind != "excitation" or (self.start_xy is None and self.start_yaw_rad == 0.0),
                "start_xy and start_yaw_rad are not used by the excitation drive (calibration "
                "scenario), which starts beside its hill: leave them out")
        require(self.start_xy is not None or self.start_yaw_rad == 0.0,
                f"start_yaw_rad {self.start_yaw_rad:g} needs start_xy: without it the robot starts "
                "on its path, facing along it")


@dataclass
class MountConfig:
    """Sensor mounting: T_base_lidar, and the IMU relative to the LiDAR (T_lidar_imu)."""

    lidar_xyz_m: tuple[float, float, float] = (0.25, 0.0, 1.15)
    lidar_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)
    imu_in_lidar_xyz_m: tuple[float, float, float] = (-0.12, 0.05, -0.35)
    imu_in_lidar_rpy_rad: tuple[float, float, float] = (0.0, 0.0, 1.5707963267948966)
    gnss_xyz_m: tuple[float, float, float] = (-0.2, 0.0, 1.45)


@dataclass
class LidarConfig:
    """RS-16 spinning LiDAR (see module docstring for the datasheet figures)."""

    enabled: bool = True
    rate_hz: float = 10.0
    elevations_deg: tuple[float, ...] = tuple(float(e) for e in range(-15, 16, 2))
    azimuth_step_deg: float = 0.2
    min_range_m: float = 0.4
    max_range_m: float = 150.0
    range_noise_m: float = 0.02
    dropout_probability: float = 0.01
    far_dropout_start_m: float = 60.0   # beyond: returns fade out linearly to max range
    layout: str = "robosense"           # PointCloud2 field convention (datasets.record_messages.LIDAR_LAYOUTS; xyzi: no point times)
    stamp_at: str = "start"             # header stamp: sweep start (points stamped after it)

    def __post_init__(self):
        require(self.rate_hz > 0, "lidar rate_hz must be positive")
        require(len(self.elevations_deg) >= 1, "lidar needs at least one beam")
        require(0 < self.azimuth_step_deg <= 10, "azimuth_step_deg must be in (0, 10]")
        require(0 <= self.min_range_m < self.max_range_m, "lidar ranges must satisfy 0 <= min < max")
        require(self.range_noise_m >= 0 and 0 <= self.dropout_probability < 1, "lidar noise settings out of range")
        require(self.layout in LIDAR_LAYOUT_NAMES, f"unknown lidar layout '{self.layout}' (known: {', '.join(LIDAR_LAYOUT_NAMES)})")
        require(self.stamp_at in ("start", "end"), "lidar stamp_at must be 'start' or 'end'")


@dataclass
class ImuConfig:
    """6-axis MEMS IMU (see module docstring). time_offset_s > 0: the stamps are late."""

    enabled: bool = True
    rate_hz: float = 200.0
    gyro_noise_density: float = 0.005       # rad/s/sqrt(Hz)
    accel_noise_density: float = 0.02       # m/s^2/sqrt(Hz)
    gyro_bias_random_walk: float = 5.0e-5   # rad/s^2/sqrt(Hz)
    accel_bias_random_walk: float = 5.0e-4  # m/s^3/sqrt(Hz)
    gyro_bias_initial_radps: float = 0.003  # 1-sigma per axis of the turn-on bias
    accel_bias_initial_mps2: float = 0.03
    gravity_mps2: float = 9.80665
    time_offset_s: float = 0.0
    noise: bool = True

    def __post_init__(self):
        require(self.rate_hz > 0, "imu rate_hz must be positive")
        require(min(self.gyro_noise_density, self.accel_noise_density, self.gyro_bias_random_walk,
                    self.accel_bias_random_walk, self.gyro_bias_initial_radps, self.accel_bias_initial_mps2) >= 0,
                "imu noise settings must be >= 0")


@dataclass
class OdometryConfig:
    """Wheel odometry from the wheel speeds, blind to slip, with scale and track-width errors.

    Like skid-steer drivers in the field, it divides by an effective track width calibrated for
    the nominal turn slip (c / (1 - turn_slip)), so its yaw is right on average; the slip's
    variation, the longitudinal slip, sideways creep and these errors still make it drift."""

    enabled: bool = True
    rate_hz: float = 50.0
    calibrated_turn_slip: bool = True
    scale_error: float = 0.015
    track_width_error: float = 0.03
    speed_noise_mps: float = 0.01


@dataclass
class Scan2DConfig:
    """LaserScan made from the 3D sweep's height band (pointcloud_to_laserscan style)."""

    enabled: bool = True
    min_height_m: float = 0.2
    max_height_m: float = 2.0
    angle_increment_deg: float = 0.5
    range_max_m: float = 30.0

    def __post_init__(self):
        require(self.min_height_m < self.max_height_m, "scan2d min_height_m must be below max_height_m")
        require(self.angle_increment_deg > 0, "scan2d angle_increment_deg must be positive")


@dataclass
class GnssConfig:
    enabled: bool = True
    rate_hz: float = 1.0
    horizontal_sigma_m: float = 0.5
    vertical_sigma_m: float = 1.0
    origin_lat_deg: float = 34.7466     # WGS84 of the world origin
    origin_lon_deg: float = 113.6253
    origin_alt_m: float = 110.0


@dataclass
class TfStaticConfig:
    """What /tf_static carries: the true extrinsics, nothing, or perturbed ones."""

    mode: str = "true"   # true | omit | perturbed
    perturb_rotation_deg: float = 2.0
    perturb_translation_m: float = 0.05

    def __post_init__(self):
        require(self.mode in ("true", "omit", "perturbed"), f"tf_static mode must be true, omit or perturbed, got '{self.mode}'")


@dataclass
class TopicsConfig:
    points: str = "/points"
    imu: str = "/imu"
    odom: str = "/odom"
    scan: str = "/scan"
    fix: str = "/fix"


@dataclass
class GtMapConfig:
    resolution_m: float = 0.05
    min_height_m: float = 0.2
    max_height_m: float = 2.0

    def __post_init__(self):
        require(self.resolution_m > 0, "gt_map resolution_m must be positive")
        require(self.min_height_m < self.max_height_m, "gt_map min_height_m must be below max_height_m")


@dataclass
class SimConfig:
    scenario: str = "orchard-rows"
    seed: int = 0
    duration_s: float | None = None    # None: until the trajectory ends
    bag_format: str = "ros2"
    bag_storage: str = "sqlite3"
    world: WorldConfig = field(default_factory=WorldConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    trajectory: TrajectoryConfig = field(default_factory=TrajectoryConfig)
    mount: MountConfig = field(default_factory=MountConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    scan2d: Scan2DConfig = field(default_factory=Scan2DConfig)
    gnss: GnssConfig = field(default_factory=GnssConfig)
    tf_static: TfStaticConfig = field(default_factory=TfStaticConfig)
    topics: TopicsConfig = field(default_factory=TopicsConfig)
    gt_map: GtMapConfig = field(default_factory=GtMapConfig)
    ground_truth_rate_hz: float = 200.0

    def __post_init__(self):
        require(self.scenario in SCENARIOS, f"unknown scenario '{self.scenario}' (known: {', '.join(SCENARIOS)})")
        require(self.bag_format in BAG_FORMATS, f"bag format must be ros1 or ros2, got '{self.bag_format}'")
        require(self.bag_storage in ("sqlite3", "mcap"), f"bag storage must be sqlite3 or mcap, got '{self.bag_storage}'")
        # numpy seed sequences take only non-negative integers; the casting process would fail later
        require(self.seed >= 0, f"seed must be a non-negative integer, got {self.seed}")
        require(self.duration_s is None or (math.isfinite(self.duration_s) and self.duration_s >= MIN_DURATION_S),
                f"duration_s must be finite and at least {MIN_DURATION_S} s, got {self.duration_s}")
        require(self.ground_truth_rate_hz > 0, "ground_truth_rate_hz must be positive")
