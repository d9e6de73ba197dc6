"""Calibration settings; the defaults document what a ground robot's recording supports.

The thresholds turn the information of the data into words: a quantity whose 1-sigma exceeds its
`*_unobservable_*` limit is reported "unobservable" and keeps its prior.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from datasets.config import require
from slam.config import OdometryConfig


def lidar_only_odometry() -> OdometryConfig:
    """The project's registration without the IMU (the IMU is what is being calibrated) and without
    wheel odometry (its frame is the base, not the LiDAR). Every sweep is deskewed again with its
    registered motion: the constant-velocity guess lags in the spin starts and stops that carry the
    time offset (30 s calibration bag: 22 ms offset error without, 7 ms with). Its poses still trail
    each change of the rate by that scheme; calibration.deskew_lag puts them back at the sweep ends."""
    cfg = OdometryConfig(use_imu=False, use_wheel_odometry=False)
    cfg.scan.redeskew_m = 0.0
    cfg.icp.reuse_last_fit = False   # every sweep registered afresh once deskewed again
    return cfg


@dataclass
class CalibrationConfig:
    max_time_offset_s: float = 0.2          # cross-correlation searches +-this
    accel_window_s: float = 1.0             # half-width of the position second differences (lever arm):
    # the signal grows with it, LiDAR position jitter shrinks with it (145 s figure-eights: 0.5 s -> 9 cm, 1.0 s -> 1 cm)
    substeps_per_imu_sample: float = 1.0    # gyro integration: sub-steps per IMU period (linear interpolation)
    increment_s: float = 0.5                # hand-eye increments span this long (rotation.HandEye): long against
    # the odometry's errors in turn starts (145 s, 5 seeds: offset +5.8..+23 ms from 0.1 s increments, mean +1.3 ms
    # from 0.5 s), short against large rotations, whose gyro errors add up (EuRoC V1_02: 0.15 deg at 0.5 s, 0.24 at 1 s)
    robust_scale: float = 3.0               # residuals beyond this many sigma are down-weighted (soft L1)
    gyro_alignment_sigma_deg: float = 0.03  # 1-sigma per axis of the gyro's axes against the IMU frame that a
    # reference or a URDF names: the hand-eye finds the gyro's axes, and their factory alignment (MEMS IMUs specify
    # +-0.05..0.1 deg axis to axis) leaves no trace in any residual. Added to the rotation's covariance. EuRoC V1_02
    # against its reference: 0.074 / -0.115 / 0.055 deg off, 0.021 / 0.032 / 0.020 claimed from the data alone (3.5 /
    # 3.6 / 2.8 sigma), alike from every part of the flight (refits leaving out a tenth each spread 0.02-0.04 deg) and
    # not in the residuals' spread (reduced chi-square 1.16: scaling by it gains 8 %); with this term 2.0 / 2.6 / 1.5
    # sigma. 0 for an ideal gyro such as the simulator's (145 s seeds 0-4: error / sigma RMS over the axes 0.86 -> 0.75)
    rotation_unobservable_deg: float = 0.5  # 1-sigma above this: "unobservable"
    translation_unobservable_m: float = 0.03
    time_offset_unobservable_s: float = 0.005
    min_rotation_deg: float = 20.0          # less total rotation than this: too little motion for anything
    min_scans: int = 20
    min_imu_coverage: float = 0.95          # IMU span / LiDAR span below this: said, and the overlap alone used
    odometry_processes: int = 2             # LiDAR-only odometry in this many time segments at once, at most the usable
    # cores (0: all of them). Two: a 5-minute recording takes about 22-26 s on two idle cores instead of 38-43 s (estimated
    # from the CPU per process; at load 4-5: 31-39 s against 48-55 s), and with segment_map_sweeps as accurate: 145 s
    # seeds 0-4, LIO ATE with the calibration / with the true extrinsics
    # 0.98, 0.77, 1.08, 0.96, 1.02 (mean 0.96, all within the 1.10 target) against one process's 1.01, 0.91, 1.14, 0.98,
    # 0.97 (mean 1.00) and two segments keeping the warm-up's map 1.17, 0.84, 1.03, 1.06, 0.93 (mean 1.01); rotation errors
    # 0.047-0.113 deg (one process 0.035-0.117), offset errors within 0.23 ms of one process's. That ratio moves by 11 %
    # with 0.003 deg and 0.2 ms of calibration difference (seed 2, two / one process: 1.03 / 1.14), so the seeds show
    # no accuracy difference between the three. More segments: more joins, not measured
    segment_warmup_s: float = 10.0          # a segment's first seconds (zero-velocity start, a map of its own first sweeps),
    # dropped (145 s figure-eights, a segment from 60 s: 0.5 s rotation increments 9 mrad off the truth over its first 4 s,
    # 1.2-1.7 like one run's from 8 s; 1 s accelerations 0.09-0.1 m/s^2 off until 8 s, 0.03-0.06 like one run's after)
    segment_map_sweeps: int = 40            # after its warm-up a later segment's map is rebuilt from its last this many
    # sweeps (0: it keeps the warm-up's, whose first registrations from a start in motion stay in the map, which forgets
    # only beyond the range). 300 s figure-eights (seed 5, start 145 s): the later segment's 0.5 s rotation increments
    # 2.35 -> 1.02 mrad off the truth (one process on the same sweeps 0.98; 20 sweeps, of which the index delay leaves
    # one searchable at the restart: 1.20)
    min_segment_s: float = 40.0             # segments shorter than this: fewer processes (one for short recordings)
    odometry: OdometryConfig = field(default_factory=lidar_only_odometry)

    def __post_init__(self):
        require(self.max_time_offset_s > 0, "max_time_offset_s must be positive")
        require(self.accel_window_s > 0, "accel_window_s must be positive")
        require(self.increment_s >= 0, "increment_s must be >= 0 (0: from each pose to the next)")
        require(self.substeps_per_imu_sample >= 1, "substeps_per_imu_sample must be >= 1")
        require(self.robust_scale > 0, "robust_scale must be positive")
        require(self.gyro_alignment_sigma_deg >= 0, "gyro_alignment_sigma_deg must be >= 0")
        for name in ("rotation_unobservable_deg", "translation_unobservable_m", "time_offset_unobservable_s",
                     "min_rotation_deg"):
            require(getattr(self, name) > 0, f"{name} must be positive")
        require(self.min_scans >= 3, "min_scans must be >= 3")
        require(0 < self.min_imu_coverage <= 1, "min_imu_coverage must lie in (0, 1]")
        require(self.odometry_processes >= 0, "odometry_processes must be >= 0 (0: the usable cores)")
        require(self.segment_warmup_s > 0, "segment_warmup_s must be positive")
        require(self.segment_map_sweeps >= 0, "segment_map_sweeps must be >= 0 (0: keep the warm-up's map)")
        require(self.min_segment_s > self.segment_warmup_s, "min_segment_s must exceed segment_warmup_s")
