"""Odometry settings. The defaults document an orchard robot: 16-beam LiDAR at 10 Hz, 200 Hz
MEMS IMU, trunks of about 0.1 m that must survive the voxel filters."""

from __future__ import annotations

from dataclasses import dataclass, field

from datasets.config import require
from mapping.config import ProjectionConfig


@dataclass
class ScanConfig:
    min_range_m: float = 1.0          # the robot's own body and the mast
    # Points beyond are dropped and the map forgets beyond it. 60 m keeps the returns a 16-beam
    # sensor places reliably and, on a car's HDL-64, still tens of thousands of points a scan (the
    # shared KITTI frames drift 0.5 % with it); KISS-ICP's 100 m suits only dense long-range sensors.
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
        require(self.redeskew_m >= 0, "redeskew_m must be >= 0")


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
    # At least this share of that subsample lies off the ground (slam/coarse_registration.py:
    # off_ground), where the scan has as many: the ground observes height, roll and pitch only. A
    # LiDAR pitched 0.3 rad down reaches trunks and canopy only behind it: 9-13 % of its scan in
    # the first 6 s (level 31 %), the smallest x/y/yaw eigenvalue of the information (the others
    # marginalised) ~590 (level 1450); with 0.3 ~1130 (25 s orchard bags, ATE seeds 11 / 3 / 5:
    # 0.115 / 0.068 / 0.018 -> 0.060 / 0.043 / 0.016 m; 0.5 did no better, 0.2 0.071 / 0.050). Level
    # scans hold more: the held-out 490 s worlds never fell below it (ATE identical), for 2 % more
    # registration CPU. Pitched 0.2 rad its first 60 scans gain ~150 points each: seed 11 0.014 ->
    # 0.013 m, seed 3 0.016 / 0.015 / 0.020 -> 0.022 / 0.023 / 0.024 over three subsample seeds
    # (0.2: 0.020); pitch 0.1 and roll 0.2 within their subsample spread.
    structure_share: float = 0.3
    index_prune_scans: int = 50       # drop index cells beyond max_range_m this often
    # A scan's points are matched from index_delay_scans scans on (see registration.py), once the
    # sensor has also moved index_delay_min_m from where they were taken; sweeps far apart once it
    # has moved index_delay_m on; a sensor turning on the spot, after index_delay_max_scans.
    # index_delay_min_m is 0 by default: on level mounts 1.5 m cost the held-out orchard worlds
    # 4-12 % ATE; for a LiDAR pitched or rolled, line_ratio does better.
    index_delay_scans: int = 20
    # ... for a LiDAR up to this high above the ground (the default 1.15 m, a 1.5 m mast); a higher one
    # waits in proportion to its height (registration.py: _delay_for_height).
    index_delay_height_m: float = 1.5
    index_delay_min_m: float = 0.0
    index_delay_m: float = 8.0
    index_delay_max_scans: int = 100
    normal_neighbours: int = 10
    # A LiDAR whose spin axis leans more than sideways_tilt_deg from the vertical (on its side, its
    # rings vertical: registration.py, _mount_settings) takes these instead of normal_neighbours and
    # correlation_points: it sees the ground only along the travel line and the trunks and canopy
    # from about 3x fewer separate places (43-46 1 m cells against 116-135 upright, as many matched
    # points), so its normals need more neighbours and its matches count less. 30 s orchard-rows
    # bags rolled 90 deg, seeds 1-7: ATE mean 0.0314 -> 0.0264 m (upright 0.0115 m: 2.74x -> 2.30x;
    # another subsample seed, seeds 1-5: 0.0297 -> 0.0260 m); seeds 1-5 with 15 / 20 / 30 neighbours
    # 0.0265 / 0.0253 / 0.0262 m, correlation 30 or 60 no better, 100 worse. For every mount, 30
    # neighbours and a third of the information cost the upright one 12-18 %.
    sideways_tilt_deg: float = 45.0
    sideways_normal_neighbours: int = 20
    sideways_correlation_points: float = 40.0
    # Where a point's neighbours lie on one line
    # (middle eigenvalue below line_ratio of the largest: across it they spread less than a seventh
    # of along it, as one scan line's 0.9 m does by its 2 cm range noise, while two lines 0.17 m
    # apart reach 0.1) lying across the vertical, its normal is then the vertical, the ground's
    # (slam/map_index.py: _surface_normal). Such lines are mostly rings drawn on the ground; their
    # own smallest axis follows the range noise, across the beam, and pulled the sensor back as it
    # sped up from rest, most with a tilted LiDAR, whose rings lie close and steep (25 s orchard
    # bags, ATE at 0 -> 0.02: pitched 0.2 rad 0.068 / 0.105 -> 0.015 / 0.017 m, seeds 11 / 3).
    # On by default, so that a tilted mount needs no setting: the level 25 s bags gain too (0.0227 /
    # 0.0215 -> 0.0151 / 0.0187 m); the level held-out worlds of 490 s move +6 / -1 / +7 % (seeds 1 /
    # 2 / 3; a null change of the subsample seed alone moves seed 3 by 12 %). 0 restores the PCA normal.
    line_ratio: float = 0.02
    # A map point's cached normal (of normal_neighbours) is recomputed once this share of its
    # neighbourhood has arrived since (slam/map_index.py: MapIndex refresh_share; 0: at each point
    # that arrives within it, exact).
    normal_refresh_share: float = 0.5
    degenerate_ratio: float = 0.02    # translation eigenvalue ratio below this: degenerate scan
    # While the motion is unknown (the first registration, dropped scans) the scan is first found
    # coarsely (slam/coarse_registration.py): from rest the guess is "no motion", and scans of a
    # throttled topic or a car lie metres apart. A translation search within coarse_search_m on a
    # grid of coarse_search_voxel_m, then coarse_screen_iterations of KISS-ICP point-to-point from
    # the guess and the best coarse_candidates shifts; those that screen about as well as the best
    # go on to convergence at coarse_voxels_m (coarse first), and the best fit wins if clearly better
    # than the guess.
    coarse_search_m: float = 6.0      # a car at 2 Hz moves 4-6 m a scan; the cost grows with its square
    coarse_search_voxel_m: float = 1.0
    coarse_voxels_m: tuple[float, ...] = (1.0,)
    coarse_candidates: int = 3
    # A start in the right basin fits almost as well as converged after 3 iterations (KITTI scans
    # 4 m apart: 0.83 of the scan near the map against 0.26-0.46 for the others); they mostly
    # converge to the same pose, 10-40 iterations each.
    coarse_screen_iterations: int = 5
    # When the fine stage does not converge in refine_iterations, the search runs again (the first
    # one shifts only) over these yaw offsets of the guess too, and its result is kept only where it
    # fits better: a turn that starts or ends between scans 0.5 s apart leaves the constant-velocity
    # guess 10-20 degrees off.
    coarse_yaws_deg: tuple[float, ...] = (0.0, -10.0, 10.0, -20.0, 20.0)
    # That search's candidates and screening iterations: it has the registration's pose to beat, and
    # at the simulated 4 m/s drive's turn end (every 5th scan, subsample seeds 0-5) two candidates
    # screened for 3 iterations found it to the bit as three for 5 did, in 16-19 ms against 19-23.
    coarse_retry_candidates: int = 2
    coarse_retry_screen_iterations: int = 3
    # ... unless its last step is below this (rad and m): then it is creeping along a weakly observed
    # direction near its end (simulated 4 m/s drive: 2-12 mm an iteration, the search kept every one
    # of them), not stepping 0.1 m and 1 deg an iteration out of a guess 17 degrees off.
    unconverged_step: float = 0.03
    # The LiDAR-only step's first registration gives up (and the search follows at once) where its
    # steps stay longer than stall_step on each of the last three after stall_iterations: out of its
    # basin, it would run out of iterations still stepping (simulated 4 m/s drive every 5th scan,
    # subsample seeds 0-5: the steps 4-6 of every other registration include one below 0.04, of the
    # turn's end 18 deg off 0.06-0.15 m; converging ones shrink below 0.035 by then). 0: never.
    stall_iterations: int = 6
    stall_step: float = 0.05
    # LiDAR-only: a sweep deskewed again (or searched) is registered again from where its first
    # registration left off, on the same subsample and matches (3-4x cheaper a first iteration).
    # Off: afresh on a new subsample, as calibration's odometry registers: with the reuse its poses
    # trailed a spin start by up to 11.0 mrad (8.7 afresh), 4.6 mrad at the sweep ends (3.1 afresh;
    # 15 s calibration drive, seed 0).
    reuse_last_fit: bool = True
    # Correspondences are searched within 3 thresholds, at most this far: a query's cost grows with
    # the cube of the radius, and after large deviations the threshold grows to metres (scans 4 m
    # apart: 3.5 m); what lies further is the coarse stage's job. KISS-ICP's reach is similar (the
    # 27 voxels around a point). Orchard rows: 3 thresholds are 0.7 m, below it.
    max_correspondence_m: float = 1.5
    # Point-to-plane Gauss-Newton (registration._gauss_newton): H + refine_damping x mean(diag H) x I
    # keeps a weakly observed direction (along a row) from taking an unbounded step, and each step's
    # rotation is capped at refine_max_rotation_step_rad (its translation at the adaptive threshold):
    # a linearisation far from the solution cannot throw the pose out of the basin in one step.
    refine_damping: float = 1e-3
    refine_max_rotation_step_rad: float = 0.1

    def __post_init__(self):
        require(self.method in ("kiss_point_to_plane", "point_to_plane", "kiss"),
                f"method must be kiss_point_to_plane, point_to_plane or kiss, got '{self.method}'")
        require(self.max_iterations >= 1, "max_iterations must be >= 1")
        require(self.refine_iterations >= 0, "refine_iterations must be >= 0")
        require(self.threads >= 1, "threads must be >= 1")
        require(self.min_motion_m >= 0, "min_motion_m must be >= 0")
        for name in ("refine_convergence", "convergence", "initial_threshold_m"):
            require(getattr(self, name) > 0, f"{name} must be positive")
        require(self.point_sigma_m > 0, "point_sigma_m must be positive")
        require(self.correlation_points >= 1, "correlation_points must be >= 1")
        require(self.hessian_points >= 50, "hessian_points must be >= 50")
        require(0 <= self.structure_share <= 1, "structure_share must lie in [0, 1]")
        require(self.index_prune_scans >= 1, "index_prune_scans must be >= 1")
        require(self.index_delay_scans >= 0, "index_delay_scans must be >= 0")
        require(self.index_delay_m > 0, "index_delay_m must be positive")
        require(self.index_delay_height_m > 0, "index_delay_height_m must be positive")
        require(0 <= self.index_delay_min_m <= self.index_delay_m, "index_delay_min_m must lie in [0, index_delay_m]")
        require(self.index_delay_max_scans >= self.index_delay_scans, "index_delay_max_scans must be >= index_delay_scans")
        require(self.normal_neighbours >= 3, "normal_neighbours must be >= 3")
        require(self.sideways_normal_neighbours >= 3, "sideways_normal_neighbours must be >= 3")
        require(0 <= self.sideways_tilt_deg <= 90, "sideways_tilt_deg must lie in [0, 90]")
        require(self.sideways_correlation_points >= 1, "sideways_correlation_points must be >= 1")
        require(0 <= self.line_ratio < 1, "line_ratio must lie in [0, 1)")
        require(0 <= self.normal_refresh_share <= 1, "normal_refresh_share must lie in [0, 1]")
        require(0 < self.degenerate_ratio < 1, "degenerate_ratio must lie in (0, 1)")
        self.coarse_voxels_m = tuple(float(v) for v in self.coarse_voxels_m)
        require(all(v > 0 for v in self.coarse_voxels_m), "coarse_voxels_m must be positive sizes (empty: no coarse stage)")
        require(self.coarse_search_m >= 0, "coarse_search_m must be >= 0")
        require(self.coarse_search_voxel_m > 0, "coarse_search_voxel_m must be positive")
        require(self.coarse_candidates >= 1, "coarse_candidates must be >= 1")
        require(self.coarse_screen_iterations >= 1, "coarse_screen_iterations must be >= 1")
        require(self.coarse_retry_candidates >= 1, "coarse_retry_candidates must be >= 1")
        require(self.coarse_retry_screen_iterations >= 1, "coarse_retry_screen_iterations must be >= 1")
        self.coarse_yaws_deg = tuple(float(v) for v in self.coarse_yaws_deg) or (0.0,)
        require(self.unconverged_step >= 0, "unconverged_step must be >= 0")
        require(self.stall_iterations >= 0, "stall_iterations must be >= 0")
        require(self.stall_step > 0, "stall_step must be positive")
        require(self.max_correspondence_m > 0, "max_correspondence_m must be positive")
        require(self.refine_damping >= 0, "refine_damping must be >= 0")
        require(self.refine_max_rotation_step_rad > 0, "refine_max_rotation_step_rad must be positive")


@dataclass
class ImuConfig:
    gravity_mps2: float = 9.80665
    # White-noise densities; where the initial window's samples show clearly more (consecutive
    # differences: slam/initialization.py, density_in_use), the preintegration uses what they show.
    gyro_noise: float = 5e-3          # rad/s/sqrt(Hz)
    accel_noise: float = 3e-2         # m/s^2/sqrt(Hz)
    gyro_bias_walk: float = 2e-5      # rad/s^2/sqrt(Hz)
    accel_bias_walk: float = 5e-4     # m/s^3/sqrt(Hz)
    integration_sigma: float = 1e-4
    init_window_s: float = 0.5        # IMU span used for the initial gravity and biases
    level_samples: int = 20           # accelerometer samples averaged to level the first pose (0.1 s at 200 Hz)
    # Sample scatter of a static window; 1.5x the samples' own white noise where larger (a noisy or fast IMU)
    static_gyro_std_radps: float = 0.3
    static_accel_std_mps2: float = 1.0
    static_speed_mps: float = 0.2     # registered mean speed below this (with a steady IMU): a static start.
    # LiDAR-only registrations wander by a few cm before the IMU joins: 0.2 m/s over the window is twice that.
    # Below half of it (and no step between the window's halves) the start is static at once; between the
    # two, the next window decides: a set-off at the window's start ends it at twice its mean speed.
    # Plausibility limits: beyond them the estimate has diverged and the estimator resets. They must
    # pass every platform the toolkit serves (orchard robots and a Husky at 1-2 m/s, cars on a
    # highway at 30-40 m/s, drones at up to 20 m/s) and still catch a diverged IMU integration,
    # whose velocity grows by metres per second each second.
    max_speed_mps: float = 70.0       # 250 km/h: above any road vehicle
    max_gyro_bias_radps: float = 0.2  # 11 deg/s: MEMS gyros drift by hundredths of that
    max_accel_bias_mps2: float = 1.5  # 0.15 g: three times a consumer MEMS accelerometer's offset
    # IMU and constant-velocity guesses further apart than max_prediction_gap_m plus what a change of
    # acceleration of max_accel_change_mps2 explains over the interval (0.5 a dt^2: 5 cm at 10 Hz,
    # 1.25 m at 2 Hz): the IMU interval is not trusted. 10 m/s^2 is the onset of a car's full braking.
    max_prediction_gap_m: float = 0.5
    max_accel_change_mps2: float = 10.0
    max_gap_s: float = 0.25           # longer IMU gaps fall back to the constant-velocity guess
    # Scans held back waiting for IMU coverage of their sweep; beyond this many they go ahead
    # without it (an IMU that stopped must not stall the odometry; 0.5 s at 10 Hz).
    max_pending_scans: int = 5

    def __post_init__(self):
        for name in ("gravity_mps2", "gyro_noise", "accel_noise", "gyro_bias_walk", "accel_bias_walk",
                     "integration_sigma", "init_window_s", "max_speed_mps", "max_gap_s", "max_gyro_bias_radps",
                     "max_accel_bias_mps2", "max_prediction_gap_m", "static_gyro_std_radps", "static_accel_std_mps2",
                     "static_speed_mps"):
            require(getattr(self, name) > 0, f"{name} must be positive")
        require(self.max_accel_change_mps2 >= 0, "max_accel_change_mps2 must be >= 0")
        require(self.level_samples >= 1, "level_samples must be >= 1")
        require(self.max_pending_scans >= 0, "max_pending_scans must be >= 0")


@dataclass
class BackendConfig:
    lag_s: float = 2.0                # fixed-lag window: bounded cost per scan
    prior_rotation_sigma_rad: float = 0.01
    prior_position_sigma_m: float = 0.01
    static_velocity_sigma_mps: float = 0.02
    moving_velocity_sigma_mps: float = 3.0   # restarts after a reset or an IMU gap
    # A start on the move: the velocity prior comes from the first registrations, good to a few
    # centimetres over the init window (0.5 s): 0.3 m/s leaves room for their jitter.
    moving_start_velocity_sigma_mps: float = 0.3
    prior_gyro_bias_sigma_radps: float = 0.01
    prior_accel_bias_sigma_mps2: float = 0.2
    # Wheel odometry between two scans: its error grows with the distance driven (scale, track
    # width, a skid-steer's longitudinal slip: a few percent; the roll and pitch of the terrain,
    # which planar odometry does not see) and with the turn (the turn slip's variation), from a
    # floor per interval (speed noise, the interpolation at the scan stamps). Simulated headland,
    # 7.4 cm steps: errors 3 mm along the track (mostly systematic), 0.3-1.2 mrad of roll and
    # pitch; a fixed 0.05 m / 0.02 rad was 15-50x that and left the factor next to no weight.
    odom_translation_sigma_m: float = 0.002
    odom_translation_sigma_per_m: float = 0.05
    odom_rotation_sigma_rad: float = 0.001
    odom_rotation_sigma_per_m: float = 0.01
    odom_rotation_sigma_per_rad: float = 0.1
    # The base's sideways motion: its odometry says none, and a skid-steer creeps sideways only on a
    # cross slope (simulated rows: 0.1 mm RMS in 0.1 s, at most 0.34 mm), so across the track the
    # increment is known far better than along it (the sigmas carried to the IMU by its mount's
    # adjoint: Backend.wheel_noise). Used for the mounts odom_lateral_mounts names: "sideways" (a
    # LiDAR on its side, icp.sideways_tilt_deg, which sees the rows from few places and drifted
    # sideways with its registrations: 30 s orchard rows, seeds 1-7, ATE 0.0270 -> 0.0159 m) or
    # "all" (upright too: 0.0116 -> 0.0094 m, every seed better, but a moving start then costs 2.5
    # mm of ATE over a static one on tests/test_odometry_pipeline.py's 20 s drive-off, 0.3 mm
    # before: not yet the default); elsewhere the sideways sigma is the along-track one.
    odom_lateral_sigma_m: float = 0.0005
    odom_lateral_sigma_per_m: float = 0.01
    odom_lateral_mounts: str = "sideways"
    # iSAM2 relinearises a variable whose linear update exceeds this (rad, m, m/s and bias units
    # alike); GTSAM's default is 0.1.
    relinearize_threshold: float = 0.05

    def __post_init__(self):
        require(self.lag_s > 0, "lag_s must be positive")
        require(self.relinearize_threshold > 0, "relinearize_threshold must be positive")
        require(self.odom_lateral_mounts in ("sideways", "all"), "odom_lateral_mounts must be sideways or all")
        for name in ("static_velocity_sigma_mps", "moving_velocity_sigma_mps", "moving_start_velocity_sigma_mps",
                     "prior_rotation_sigma_rad", "prior_position_sigma_m", "prior_gyro_bias_sigma_radps",
                     "prior_accel_bias_sigma_mps2", "odom_translation_sigma_m", "odom_rotation_sigma_rad",
                     "odom_lateral_sigma_m"):
            require(getattr(self, name) > 0, f"{name} must be positive")
        for name in ("odom_translation_sigma_per_m", "odom_rotation_sigma_per_m", "odom_rotation_sigma_per_rad",
                     "odom_lateral_sigma_per_m"):
            require(getattr(self, name) >= 0, f"{name} must be >= 0")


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
    # Where a sweep's header stamp lies when its point times count up from it: auto, start or end
    # (auto: a live recording's log times tell, else the start). orchard-odometry, orchard-map,
    # orchard-localize (lio.) and orchard-calibrate (odometry.) read every bag of their run so
    # (datasets.sweep_stamps.header_stamps_at).
    lidar_header_stamp: str = "auto"

    def __post_init__(self):
        require(self.lidar_header_stamp in ("auto", "start", "end"), "lidar_header_stamp must be auto, start or end")


@dataclass(frozen=True)
class AmclConfig:
    """Particle-filter localisation. Names and defaults follow Nav2's nav2_amcl where it has them;
    what goes beyond it (recovery on, the lost/converged indicator, the scoring) is marked."""

    min_particles: int = 500
    max_particles: int = 2000
    pf_err: float = 0.05              # KLD: bound on the KL error of the sample-based posterior
    pf_z: float = 0.99                # KLD: used as the normal quantile, as Nav2 does
    kld_bin_m: float = 0.5            # KLD and clustering histogram cells (Nav2's kd-tree leaves)
    kld_bin_rad: float = 0.17453292519943295  # 10 deg
    alpha1: float = 0.2               # rotation noise from rotation
    alpha2: float = 0.2               # rotation noise from translation
    alpha3: float = 0.2               # translation noise from translation
    alpha4: float = 0.2               # translation noise from rotation
    alpha5: float = 0.2               # strafe noise from translation (omni only)
    update_min_d: float = 0.25        # motion before the next sensor update (motion below it is kept)
    update_min_a: float = 0.2
    resample_interval: int = 1
    # Beyond Nav2: resample only when the effective sample size falls below this share of the
    # set (1.0: at every update, as Nav2). 0.5 measured no better on Intel (0.065 vs 0.064 m).
    resample_neff_ratio: float = 1.0
    # Nav2 ships 0/0 (recovery off); on here: random free-space particles when the short-term
    # likelihood falls below the long-term one. The likelihood is the per-beam geometric mean of
    # the posterior (not Nav2's mean weight, which the random particles themselves drag down);
    # the slow average follows within ~20 updates so that a kidnap soon after a global start shows.
    recovery_alpha_slow: float = 0.05
    recovery_alpha_fast: float = 0.5
    # Beyond Nav2: while searching (global start, or since lost) until converged, this share of
    # the particles is random, drawn from recovery_candidates uniform free-space poses by their
    # likelihood for the scan (0: plain uniform poses, as Nav2).
    recovery_lost_fraction: float = 0.1
    # w_fast / w_slow below this injects 1 - ratio of random poses. 0.8 let a dip while tracking
    # well (FR079, 0.92 of the beams explained) hand the pose to the mirrored corridor 34 m away.
    recovery_trigger_ratio: float = 0.5
    recovery_candidates: int = 20000
    # Beyond Nav2: a global start spreads global_particles (at least max_particles), KLD-adaptive
    # down to max_particles while searching: 2000 over a building leave the true pose without a
    # particle nearby.
    global_particles: int = 20000
    # While searching, a scan's likelihood is tempered (its exponent lowered) so that the effective
    # sample size stays above this share of the set: one scan must not collapse the cloud onto
    # the first place that explains it, look-alike corridors explain it as well.
    search_min_ess_ratio: float = 0.1
    # While searching, the best cluster must have held (stayed where odometry carries it) over
    # this much driving before the filter trusts it; until then the search goes on.
    # FR079 (look-alike corridors), 5 filter seeds: settled after 0-472 s without these three
    # (the first scan's best place trusted at once), after 4.1-5.1 s with them; each one alone
    # fixed the two failing seeds over 200 s, together they are the margin.
    search_confirm_m: float = 5.0
    laser_model_type: str = "likelihood_field"   # or "beam"
    # "log_product": weights from the product of beam likelihoods raised to beam_exponent
    # (measured better); "sum_cubes": Nav2's 1 + sum(p^3).
    laser_score: str = "log_product"
    beam_exponent: float = 0.5        # beams are not independent: each counts this much
    laser_likelihood_max_dist: float = 2.0
    z_hit: float = 0.5
    z_rand: float = 0.5
    z_short: float = 0.05             # beam model only
    z_max: float = 0.05               # beam model only
    lambda_short: float = 0.1         # beam model only
    sigma_hit: float = 0.2
    max_beams: int = 60
    laser_min_range: float = -1.0     # <= 0: the scan's own range_min
    laser_max_range: float = 100.0    # <= 0: the scan's own range_max
    robot_model_type: str = "differential"  # or "omni"
    initial_cov_xx: float = 0.25
    initial_cov_yy: float = 0.25
    initial_cov_aa: float = 0.06853891945200942  # (pi/12)^2
    # Beyond Nav2: a beam is explained when its end point at the estimate lies this close to an
    # obstacle; lost when fewer than lost_explained_fraction are, or when the short/long
    # likelihood ratio falls below lost_likelihood_ratio; converged when not lost, the explained
    # share holds up against its long-term level, the best cluster holds most of the weight and
    # is compact.
    explained_dist_m: float = 0.3
    lost_explained_fraction: float = 0.4
    lost_likelihood_ratio: float = 0.5
    converged_explained_fraction: float = 0.9   # of its long-term level (which starts at 1)
    converged_cluster_weight: float = 0.8   # share of the weight in the best cluster
    converged_std_m: float = 0.5       # Nav2's flat sum_cubes scoring keeps the cloud about 0.45 m wide
    # Beyond Nav2: once converged, the estimate is refined by Gauss-Newton on the distance field
    # with up to refine_max_beams beams (slam.scan_refinement); the particles are left as they
    # are. The cloud alone is a few centimetres off (Intel 0.064 m RMSE against its corrected
    # poses, the perfect-odometry FR079 0.059 m); the scan pins the pose to about 0.02 m there.
    refine_estimate: bool = True
    refine_max_beams: int = 360
    refine_sigma_m: float = 0.05       # end point to obstacle, about the map's resolution
    refine_outlier_m: float = 0.3      # end points further from any obstacle do not pull
    # Beyond Nav2: while tracking, every alternatives_interval sensor updates, scan-ranked
    # free-space poses are refined and scored with the same beams as the estimate
    # (slam.amcl_alternatives); one that beats it by alternatives_margin (mean log-likelihood per
    # beam) on every check over alternatives_confirm_m of driving restarts the particles there.
    # A start one orchard alley over explains the scans too, only worse, for the whole run.
    alternatives_check: bool = True
    alternatives_interval: int = 4
    alternatives_candidates: int = 2000
    alternatives_pool: int = 4
    alternatives_margin: float = 0.3
    alternatives_confirm_m: float = 2.0
    alternatives_min_distance_m: float = 1.0   # nearer hypotheses are the filter's own cloud
    seed: int = 0

    def __post_init__(self):
        require(self.min_particles >= 1, f"min_particles must be >= 1, got {self.min_particles}")
        require(self.max_particles >= self.min_particles,
                f"max_particles ({self.max_particles}) must be >= min_particles ({self.min_particles})")
        require(0 < self.pf_err < 1, f"pf_err must lie in (0, 1), got {self.pf_err}")
        require(self.pf_z > 0, f"pf_z must be positive, got {self.pf_z}")
        for name in ("kld_bin_m", "kld_bin_rad", "sigma_hit", "laser_likelihood_max_dist", "beam_exponent",
                     "explained_dist_m", "converged_std_m", "lambda_short", "refine_sigma_m", "refine_outlier_m"):
            require(getattr(self, name) > 0, f"{name} must be positive, got {getattr(self, name)}")
        for name in ("alpha1", "alpha2", "alpha3", "alpha4", "alpha5", "update_min_d", "update_min_a",
                     "z_hit", "z_rand", "z_short", "z_max", "initial_cov_xx", "initial_cov_yy",
                     "initial_cov_aa"):
            require(getattr(self, name) >= 0, f"{name} must be >= 0, got {getattr(self, name)}")
        require(self.z_hit + self.z_rand > 0, "z_hit + z_rand must be positive")
        require(self.global_particles >= 1, f"global_particles must be >= 1, got {self.global_particles}")
        require(self.search_confirm_m >= 0, f"search_confirm_m must be >= 0, got {self.search_confirm_m}")
        require(self.recovery_candidates >= 0, f"recovery_candidates must be >= 0, got {self.recovery_candidates}")
        require(self.resample_interval >= 1, f"resample_interval must be >= 1, got {self.resample_interval}")
        require(self.refine_max_beams >= 3, f"refine_max_beams must be >= 3, got {self.refine_max_beams}")
        for name in ("alternatives_interval", "alternatives_candidates", "alternatives_pool"):
            require(getattr(self, name) >= 1, f"{name} must be >= 1, got {getattr(self, name)}")
        for name in ("alternatives_margin", "alternatives_confirm_m", "alternatives_min_distance_m"):
            require(getattr(self, name) >= 0, f"{name} must be >= 0, got {getattr(self, name)}")
        require(0 < self.resample_neff_ratio <= 1,
                f"resample_neff_ratio must lie in (0, 1], got {self.resample_neff_ratio}")
        require(0 <= self.recovery_alpha_slow <= self.recovery_alpha_fast <= 1,
                "recovery alphas must satisfy 0 <= recovery_alpha_slow <= recovery_alpha_fast <= 1, "
                f"got {self.recovery_alpha_slow} and {self.recovery_alpha_fast}")
        require(self.laser_model_type in ("likelihood_field", "beam"),
                f"laser_model_type must be likelihood_field or beam, got '{self.laser_model_type}'")
        require(self.laser_score in ("log_product", "sum_cubes"),
                f"laser_score must be log_product or sum_cubes, got '{self.laser_score}'")
        require(self.robot_model_type in ("differential", "omni"),
                f"robot_model_type must be differential or omni, got '{self.robot_model_type}'")
        require(self.max_beams >= 2, f"max_beams must be >= 2, got {self.max_beams}")
        require(self.laser_max_range <= 0 or self.laser_max_range > self.laser_min_range,
                "laser_max_range must exceed laser_min_range")
        for name in ("recovery_lost_fraction", "recovery_trigger_ratio", "search_min_ess_ratio",
                     "lost_explained_fraction", "converged_explained_fraction", "converged_cluster_weight",
                     "lost_likelihood_ratio"):
            require(0 <= getattr(self, name) <= 1, f"{name} must lie in [0, 1], got {getattr(self, name)}")


@dataclass(frozen=True)
class OrchardAmclConfig(AmclConfig):
    """The filter of orchard-localize: Nav2's settings except where measured better on the orchard.

    A sensor update every 0.1 m / 0.1 rad instead of 0.25 m / 0.2 rad: the rows constrain the
    along-row position weakly and more updates average it. Measured on the simulated orchard bags
    (30 s, three worlds, from 0.3 m / 5 deg off): RMSE 0.043-0.050 m -> 0.040-0.046 m; Intel
    unchanged (0.074 m). A quarter of Nav2's motion noise (alphas 0.05) tracked better still
    (0.036-0.041 m) but after a global start the cloud re-centred slowly (0.094 m vs 0.070 m).
    """

    update_min_d: float = 0.1
    update_min_a: float = 0.1


@dataclass
class LocalizeConfig:
    """Settings of `orchard-localize`: the filter, the slice of a 3D sweep, the inputs.

    `projection` must be the one the map was built with (the defaults of `orchard-map`): the slice
    keeps the same height band above the same local ground.
    """

    amcl: OrchardAmclConfig = field(default_factory=OrchardAmclConfig)
    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    slice_bin_deg: float = 1.0          # one beam per degree of azimuth; the filter uses max_beams of them
    slice_range_max_m: float = 25.0     # the map builder's GridConfig.max_range_m
    max_odometry_gap_s: float = 0.5     # a scan further than this from any odometry pose is skipped
    particle_snapshots: int = 4         # particle clouds drawn in localization.png (the first included)
    converged_error_m: float = 0.25     # with ground truth: converged once the error stays below this
    # A sweep is levelled on the base's tilt before it is sliced (slam.base_tilt): from the attitude
    # of --odometry lio, else from the bag's IMU over windows of level_window_s; a median tilt
    # beyond level_max_tilt_deg is refused (an IMU mount that is wrong).
    level_sweeps: bool = True
    level_window_s: float = 0.5
    level_max_tilt_deg: float = 30.0
    # --live: a sweep waits (at most 0.5 s) for the IMU samples before its first point (None: it is
    # levelled on those, and with a driver in step with its IMU waits for nothing), or for the IMU
    # to reach this far past its time: 0 the samples up to its time, half level_window_s centres the
    # window as offline does, at that wait in the latency where sweeps come before their points.
    level_live_ahead_s: float | None = None
    base_frame: str = "base_link"
    # Extrinsics 'x,y,z,qx,qy,qz,qw'; None: from /tf_static, else the URDF.
    T_base_lidar: str | None = None
    T_base_laser: str | None = None
    urdf: str | None = None
    lio: OdometryConfig = field(default_factory=OdometryConfig)  # --odometry lio

    def __post_init__(self):
        require(self.slice_bin_deg > 0, "slice_bin_deg must be positive")
        require(self.slice_range_max_m > 0, "slice_range_max_m must be positive")
        require(self.max_odometry_gap_s > 0, "max_odometry_gap_s must be positive")
        require(self.particle_snapshots >= 1, "particle_snapshots must be >= 1")
        require(self.converged_error_m > 0, "converged_error_m must be positive")
        require(self.level_window_s > 0, "level_window_s must be positive")
        require(0 < self.level_max_tilt_deg < 90, "level_max_tilt_deg must lie between 0 and 90")
        require(self.level_live_ahead_s is None or 0 <= self.level_live_ahead_s <= 0.5 * self.level_window_s,
                "level_live_ahead_s must lie between 0 and half level_window_s")
