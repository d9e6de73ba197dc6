"""Settings of 2D SLAM (laser + odometry logs): front end, keyframes, loop closures, graph."""

from __future__ import annotations

from dataclasses import dataclass

ROBUST_LOOPS = ("huber", "cauchy", "none")


@dataclass
class Slam2dConfig:
    """Defaults document the system; `orchard-map --dump-config` shows them under `slam2d`.

    Front end: a scan moved at least `min_motion_m` / `min_motion_rad` by odometry since the last
    matched one is matched against the submap of the last `submap_keyframes` keyframes (search
    +-`local_window_m`, +-`local_window_rad` around the odometry guess, then Gauss-Newton with the
    odometry as prior: `odometry_sigma_m` + `odometry_sigma_per_m` * distance, the same in rad,
    on the scan points within `match_pair_m` of the submap: the others are what the submap lacks,
    and their pull on its nearest points would bias the match).
    A matched scan `keyframe_m` / `keyframe_rad` from the last keyframe becomes a keyframe.
    The local submap holds the keyframe points that a keyframe at least `confirm_baseline_m` away confirms
    within `confirm_radius_m` (returns that travel with the sensor, such as the ground in a planar
    scan cut from a 3D sweep, are left out).
    Loop closures: every `loop_every` keyframes, keyframes older than `loop_min_gap` keyframes
    within `loop_radius_m` (+ `loop_radius_per_m` per metre since the last closure, at most
    `loop_max_radius_m`) of the current estimate; the nearest is matched against its submap
    (+-`loop_submap_half` keyframes around it) over the whole radius and +-`loop_window_rad`;
    accepted when its score reaches `loop_min_score`, `loop_min_inliers` of the points lie within
    0.1 m after refinement, and its correction of the current pose agrees with the graph's (within
    `consistency_m` / `consistency_rad`) or with another recent closure's.
    At the end, with `final_refinement`, every keyframe and then every scan is refined against the
    keyframes within `final_window_keyframes` of its keyframe, placed by the optimised poses.
    """

    max_range_m: float = 25.0
    scan_voxel_m: float = 0.05
    min_motion_m: float = 0.05
    min_motion_rad: float = 0.035
    keyframe_m: float = 0.25
    keyframe_rad: float = 0.17
    submap_keyframes: int = 30
    resolution_m: float = 0.05
    field_sigma_m: float = 0.07
    field_levels: int = 5
    confirm_radius_m: float = 0.1
    confirm_baseline_m: float = 0.2
    local_window_m: float = 0.3
    local_window_rad: float = 0.2
    angle_step_rad: float = 0.0075
    min_local_score: float = 0.25
    match_pair_m: float = 0.1
    odometry_sigma_m: float = 0.05
    odometry_sigma_per_m: float = 0.2
    odometry_sigma_rad: float = 0.02
    odometry_sigma_per_rad: float = 0.2
    edge_sigma_m: float = 0.02
    edge_sigma_rad: float = 0.005
    loop_closure: bool = True
    loop_every: int = 2
    loop_min_gap: int = 40
    loop_radius_m: float = 2.0
    loop_radius_per_m: float = 0.02
    loop_max_radius_m: float = 6.0
    loop_window_rad: float = 0.35
    loop_submap_half: int = 15
    loop_min_score: float = 0.55
    loop_min_inliers: float = 0.8
    loop_sigma_m: float = 0.05
    loop_sigma_rad: float = 0.01
    consistency_m: float = 0.15
    consistency_rad: float = 0.03
    robust_loops: str = "cauchy"
    robust_kernel_width: float = 3.0
    final_refinement: bool = True
    final_window_keyframes: int = 20

    def __post_init__(self):
        positive = {k: v for k, v in vars(self).items() if isinstance(v, (int, float)) and not isinstance(v, bool) and k not in (
            "min_motion_m", "min_motion_rad", "min_local_score", "odometry_sigma_per_m", "odometry_sigma_per_rad",
            "loop_radius_per_m")}
        for name, value in positive.items():
            if not value > 0:
                raise ValueError(f"slam2d.{name} must be positive, got {value}")
        for name in ("min_motion_m", "min_motion_rad", "odometry_sigma_per_m", "odometry_sigma_per_rad",
                     "loop_radius_per_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"slam2d.{name} must be non-negative, got {getattr(self, name)}")
        for name in ("min_local_score", "loop_min_score", "loop_min_inliers"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"slam2d.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.robust_loops not in ROBUST_LOOPS:
            raise ValueError(f"slam2d.robust_loops must be one of {', '.join(ROBUST_LOOPS)}, got {self.robust_loops!r}")
        if self.loop_max_radius_m < self.loop_radius_m:
            raise ValueError("slam2d.loop_max_radius_m must be at least loop_radius_m")
