"""Odometry settings. The defaults document an orchard robot: 16-beam LiDAR at 10 Hz, 200 Hz
MEMS IMU, trunks of about 0.1 m that must survive the voxel filters."""

from __future__ import annotations

from dataclasses import dataclass, field

from datasets.config import require


@dataclass
class ScanConfig:
    min_range_m: float = 1.0          # the robot's own body and the mast
    max_range_m: float = 60.0
    map_voxel_m: float = 0.3          # KISS-ICP would take max_range/100 = 0.6 m: trunks would vanish
    insert_voxel_m: float = 0.15      # points added to the map per scan
    source_voxel_m: float = 0.3       # points registered per scan
    max_points_per_voxel: int = 8     # inserts come 0.15 m apart: at most 8 fit a 0.3 m voxel
    min_points: int = 50              # fewer usable points than this: the scan is rejected
    redeskew_m: float = 0.05          # LiDAR-only: a registration this far from the guess is deskewed again

    def __post_init__(self):
        require(0.0 <= self.min_range_m < self.max_range_m, "min_range_m must be >= 0 and below max_range_m")
        for name in ("map_voxel_m", "insert_voxel_m", "source_voxel_m"):
            require(getattr(self, name) > 0, f"{name} must be positive")
        require(self.max_points_per_voxel >= 1, "max_points_per_voxel must be >= 1")
        require(self.min_points >= 3, "min_points must be >= 3")


@dataclass
class IcpConfig:
    # "kiss_point_to_plane": KISS-ICP, then point-to-plane Gauss-Newton from its result;
    # "point_to_plane": Gauss-Newton from the prediction; "kiss": KISS-ICP alone (Hessian at its result)
    method: str = "point_to_plane"
    max_iterations: int = 100        # KISS-ICP's; the refinement takes at most refine_iterations
    refine_iterations: int = 10
    refine_convergence: float = 4e-3  # |step| in rad and m (the prediction is close: 2-3 steps on orchard rows)
    convergence: float = 1e-4
    initial_threshold_m: float = 1.0
    min_motion_m: float = 0.05
    threads: int = 2
    point_sigma_m: float = 0.05       # point-to-plane noise of one correspondence
    correlation_points: float = 20.0  # neighbouring correspondences are not independent: count one per this many
    hessian_points: int = 1200        # subsample of the scan that is registered and gives the information
    index_prune_scans: int = 50       # drop index cells beyond max_range_m this often
    index_delay_scans: int = 20       # a scan's points are matched from this many scans on (see registration.py)
    normal_neighbours: int = 10
    degenerate_ratio: float = 0.02    # translation eigenvalue ratio below this: degenerate scan

    def __post_init__(self):
        require(self.method in ("kiss_point_to_plane", "point_to_plane", "kiss"),
                f"method must be kiss_point_to_plane, point_to_plane or kiss, got '{self.method}'")
        require(self.max_iterations >= 1, "max_iterations must be >= 1")
        require(self.point_sigma_m > 0, "point_sigma_m must be positive")
        require(self.correlation_points >= 1, "correlation_points must be >= 1")
        require(self.hessian_points >= 50, "hessian_points must be >= 50")
        require(self.index_prune_scans >= 1, "index_prune_scans must be >= 1")
        require(self.index_delay_scans >= 0, "index_delay_scans must be >= 0")
        require(self.normal_neighbours >= 3, "normal_neighbours must be >= 3")
        require(0 < self.degenerate_ratio < 1, "degenerate_ratio must lie in (0, 1)")


@dataclass
class ImuConfig:
    gravity_mps2: float = 9.80665
    gyro_noise: float = 5e-3          # rad/s/sqrt(Hz)
    accel_noise: float = 3e-2         # m/s^2/sqrt(Hz)
    gyro_bias_walk: float = 2e-5      # rad/s^2/sqrt(Hz)
    accel_bias_walk: float = 5e-4     # m/s^3/sqrt(Hz)
    integration_sigma: float = 1e-4
    init_window_s: float = 0.5        # IMU span used for the initial gravity and biases
    static_gyro_std_radps: float = 0.3
    static_accel_std_mps2: float = 1.0
    static_speed_mps: float = 0.2     # registered speed below this (with a steady IMU): a static start.
    # LiDAR-only registrations wander by a few cm before the IMU joins: 0.2 m/s over the window is twice that.
    max_speed_mps: float = 15.0       # beyond this (or biases beyond the limits) the estimator resets
    max_gyro_bias_radps: float = 0.2
    max_accel_bias_mps2: float = 1.5
    max_prediction_gap_m: float = 0.5  # IMU and constant-velocity guesses this far apart: the IMU is not trusted
    max_gap_s: float = 0.25           # longer IMU gaps fall back to the constant-velocity guess

    def __post_init__(self):
        for name in ("gravity_mps2", "gyro_noise", "accel_noise", "gyro_bias_walk", "accel_bias_walk",
                     "integration_sigma", "init_window_s", "max_speed_mps", "max_gap_s"):
            require(getattr(self, name) > 0, f"{name} must be positive")


@dataclass
class BackendConfig:
    lag_s: float = 2.0                # fixed-lag window: bounded cost per scan
    prior_rotation_sigma_rad: float = 0.01
    prior_position_sigma_m: float = 0.01
    static_velocity_sigma_mps: float = 0.02
    moving_velocity_sigma_mps: float = 3.0
    prior_gyro_bias_sigma_radps: float = 0.01
    prior_accel_bias_sigma_mps2: float = 0.2
    odom_translation_sigma_m: float = 0.05   # per scan interval
    odom_rotation_sigma_rad: float = 0.02

    def __post_init__(self):
        require(self.lag_s > 0, "lag_s must be positive")


@dataclass
class OdometryConfig:
    scan: ScanConfig = field(default_factory=ScanConfig)
    icp: IcpConfig = field(default_factory=IcpConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    backend: BackendConfig = field(default_factory=BackendConfig)
    use_imu: bool = True
    use_wheel_odometry: bool = True
    # Extrinsics 'x,y,z,qx,qy,qz,qw'; None: from /tf_static, else a URDF.
    T_base_lidar: str | None = None
    T_base_imu: str | None = None
    urdf: str | None = None
    base_frame: str = "base_link"
    min_imu_coverage: float = 0.8     # share of scan intervals with IMU below this: LiDAR-only
