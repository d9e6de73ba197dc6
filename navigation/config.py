"""Settings of navigation. The defaults document the reference robot (PAPER.md) and our choices.

The paper gives no footprint or track width; 1.0 m x 0.75 m (inscribed radius 0.375 m) matches its
collision at inflation 0.3 m and none at 0.4 m. Its local costmap used 0.5 m cells, which cannot tell
those radii apart, so both costmaps default to 0.05 m.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

from datasets.config import require
from slam.config import AmclConfig

PLANNER_NAMES = ("dijkstra", "astar", "improved-astar", "improved-astar-printed", "improved-astar-text")


@dataclass(frozen=True)
class FootprintConfig:
    length_m: float = 1.0
    width_m: float = 0.75

    def __post_init__(self):
        require(self.length_m > 0 and self.width_m > 0, "footprint length_m and width_m must be positive")

    @property
    def inscribed_radius_m(self) -> float:
        return 0.5 * min(self.length_m, self.width_m)


@dataclass(frozen=True)
class CostmapConfig:
    resolution_m: float = 0.05
    inflation_radius_m: float = 0.6
    cost_scaling_factor: float = 3.0
    occupied_threshold: int = 65  # occupancy value (0..100) from which a map cell is lethal
    obstacle_range_m: float = 2.5
    raytrace_range_m: float = 3.0
    min_obstacle_height_m: float = 0.2
    max_obstacle_height_m: float = 2.0
    local_size_m: float = 10.0

    def __post_init__(self):
        require(self.resolution_m > 0, "costmap resolution_m must be positive")
        require(self.inflation_radius_m >= 0, "inflation_radius_m must be >= 0")
        require(self.cost_scaling_factor > 0, "cost_scaling_factor must be positive")
        require(0 < self.occupied_threshold <= 100, "occupied_threshold must be in 1..100")
        require(0 < self.obstacle_range_m <= self.raytrace_range_m, "need 0 < obstacle_range_m <= raytrace_range_m")
        require(self.min_obstacle_height_m < self.max_obstacle_height_m, "min_obstacle_height_m must be below max")
        require(self.local_size_m > 2 * self.resolution_m, "local_size_m must span several cells")


@dataclass(frozen=True)
class PlannerConfig:
    name: str = "improved-astar"
    cost_penalty: float = 2.0  # step cost = length * (1 + cost_penalty * cost / 252): keeps clearance (Nav2-like)
    allow_unknown: bool = False
    # Room kept beyond the inscribed radius: the local planner checks the rectangle conservatively
    # and must find the global path drivable (also what keeps inflation radii below r_inscribed safe).
    clearance_margin_m: float = 0.15
    snap_tolerance_m: float = 0.0  # > 0: move an occupied start/goal to the nearest free cell within this
    shortcut: bool = True
    smooth: bool = True
    smooth_iterations: int = 60

    def __post_init__(self):
        require(self.name in PLANNER_NAMES, f"unknown planner '{self.name}' (known: {', '.join(PLANNER_NAMES)})")
        require(self.cost_penalty >= 0, "cost_penalty must be >= 0")
        require(self.clearance_margin_m >= 0, "clearance_margin_m must be >= 0")
        require(self.snap_tolerance_m >= 0, "snap_tolerance_m must be >= 0")
        require(self.smooth_iterations >= 0, "smooth_iterations must be >= 0")


@dataclass(frozen=True)
class DwaConfig:
    max_speed_mps: float = 0.8
    min_speed_mps: float = 0.0
    max_omega_radps: float = 1.0
    accel_mps2: float = 1.2
    alpha_accel_radps2: float = 2.0
    control_period_s: float = 0.1
    sim_time_s: float = 2.0
    sim_dt_s: float = 0.1
    v_samples: int = 20
    omega_samples: int = 21
    alpha_heading: float = 0.6
    beta_clearance: float = 0.3
    gamma_velocity: float = 0.1
    # The footprint clearance kept where the space allows (Dwa.keep_clear_m), in terms of the inflated
    # band (inflation radius - inscribed radius, negative below the inscribed radius): the larger of
    # keep_clear_m and keep_band_share x band, but never more than keep_at_inscribed_m +
    # keep_growth x band, so that every radius a user sets counts (0.3 / 0.4 / 0.6 / 1.0 m keep
    # 0.13 / 0.17 / 0.25 / 0.31 m). keep_at_inscribed_m is about the room the global path keeps
    # (PlannerConfig.clearance_margin_m 0.15 m) and a centimetre; keep_floor_m holds for radii far
    # below the inscribed one (the 0.10 m that must stay, and a localisation error).
    keep_clear_m: float = 0.25  # also: below the smaller of this and the kept clearance a rollout pays the near-collision cost
    keep_band_share: float = 0.5
    keep_at_inscribed_m: float = 0.16
    keep_growth: float = 0.4
    keep_floor_m: float = 0.12
    collision_margin_m: float = 0.02
    footprint_spacing_m: float = 0.08  # outline points checked against the local costmap
    lookahead_m: float = 2.0  # the guide node's distance; shorter in a passage inflated on both sides (Dwa.lookahead_m)
    min_lookahead_m: float = 1.0  # ... but never shorter than this (about the footprint's length)
    target_slide_m: float = 1.0  # how far the guide node may slide across the path to cheaper cells (0: never)
    rotate_in_place_rad: float = 0.9
    xy_tolerance_m: float = 0.03
    yaw_tolerance_rad: float = 0.015
    approach_radius_m: float = 1.0

    def __post_init__(self):
        require(self.max_speed_mps > 0 and self.max_omega_radps > 0, "max_speed_mps and max_omega_radps must be positive")
        require(0 <= self.min_speed_mps < self.max_speed_mps, "need 0 <= min_speed_mps < max_speed_mps")
        require(self.accel_mps2 > 0 and self.alpha_accel_radps2 > 0, "accelerations must be positive")
        require(0 < self.sim_dt_s <= self.sim_time_s, "need 0 < sim_dt_s <= sim_time_s")
        require(self.control_period_s > 0, "control_period_s must be positive")
        require(self.v_samples >= 2 and self.omega_samples >= 3, "need v_samples >= 2 and omega_samples >= 3")
        require(min(self.alpha_heading, self.beta_clearance, self.gamma_velocity) >= 0, "DWA weights must be >= 0")
        require(self.footprint_spacing_m > 0, "footprint_spacing_m must be positive")
        require(self.keep_clear_m > 0, "keep_clear_m must be positive")
        require(0 <= self.keep_band_share < 1, "keep_band_share must be in [0, 1)")
        require(self.collision_margin_m <= self.keep_floor_m <= self.keep_at_inscribed_m <= self.keep_clear_m,
                "need collision_margin_m <= keep_floor_m <= keep_at_inscribed_m <= keep_clear_m")
        require(self.keep_growth >= 0, "keep_growth must be >= 0")
        require(0 < self.min_lookahead_m <= self.lookahead_m, "need 0 < min_lookahead_m <= lookahead_m")
        require(self.target_slide_m >= 0, "target_slide_m must be >= 0")
        require(self.xy_tolerance_m > 0 and self.yaw_tolerance_rad > 0, "goal tolerances must be positive")


@dataclass(frozen=True)
class KinematicsConfig:
    track_width_m: float = 0.6
    max_wheel_speed_mps: float = 1.2

    def __post_init__(self):
        require(self.track_width_m > 0, "track_width_m must be positive")
        require(self.max_wheel_speed_mps > 0, "max_wheel_speed_mps must be positive")


LOCALISATION_METHODS = ("amcl", "ground-truth")


@dataclass(frozen=True)
class LocalisationConfig:
    """How the navigator localises: "amcl" (slam's particle filter on the map, from the scans and the
    wheel odometry, started at the mission's start with the initial spread below) or "ground-truth"
    (the simulator's true pose plus Gaussian noise of the noise_* sigmas, for experiments)."""

    method: str = "amcl"
    noise_xy_m: float = 0.02
    noise_yaw_deg: float = 0.5
    initial_sigma_xy_m: float = 0.1     # the start is known to about this (1 sigma, each axis)
    initial_sigma_yaw_deg: float = 3.0
    # > 0: AMCL scores scans against the obstacles' surfaces on cells this many times finer
    # (navigation.localisation.surface_map). Right for a planar laser on hard cell walls (the map
    # worlds of navigation.experiments: corridor RMSE 3.0 -> 0.7 cm); wrong where the scan reaches
    # into foliage (the simulator's LiDAR band: obstacles scenario 3.0 -> 5.9 cm). 0: the map as built.
    surface_upsample: int = 0
    # The simulator's sweeps are sliced level on the base's tilt, as offline orchard-localize slices
    # and levels a bag's (slam.base_tilt): the band of a LiDAR 0.8 m up a tilted robot leans with it
    # (a 6 %/3 % slope: 0.10 -> 0.023 m RMSE). false: sliced as the tilted robot stands.
    level_sweeps: bool = True
    seed: int = 0
    # The robot stops within 3 cm of a waypoint: sensor updates every 0.1 m / 0.1 rad. Nav2's
    # 0.25 m / 0.2 rad: 1.3-1.9 cm RMS along an orchard alley instead of 0.7-1.1 cm. A config file
    # that sets `amcl` starts from AmclConfig's own (Nav2) defaults. No refinement against the map:
    # it pins planar-laser scans on hard walls (Intel 0.064 -> 0.031 m), but the simulator's LiDAR
    # band reaches into foliage and the refined pose follows it (obstacles scenario 0.041 -> 0.053 m).
    amcl: AmclConfig = field(default_factory=lambda: AmclConfig(update_min_d=0.1, update_min_a=0.1,
                                                                refine_estimate=False))

    def __post_init__(self):
        require(self.method in LOCALISATION_METHODS,
                f"unknown localisation method '{self.method}' (known: {', '.join(LOCALISATION_METHODS)})")
        require(self.noise_xy_m >= 0 and self.noise_yaw_deg >= 0, "localisation noise must be >= 0")
        require(self.initial_sigma_xy_m > 0 and self.initial_sigma_yaw_deg > 0, "initial sigmas must be positive")
        require(0 <= self.surface_upsample <= 4, "surface_upsample must be in 0..4")


@dataclass(frozen=True)
class MissionConfig:
    cruise_speed_mps: float = 0.8
    replan_period_s: float = 1.0  # global costmap update rate of the paper (1 Hz)
    max_duration_s: float = 600.0
    blocked_timeout_s: float = 10.0  # no admissible command and no path this long: stop and report

    def __post_init__(self):
        require(self.cruise_speed_mps > 0, "cruise_speed_mps must be positive")
        require(self.replan_period_s > 0 and self.max_duration_s > 0, "periods must be positive")


@dataclass(frozen=True)
class NavigationConfig:
    footprint: FootprintConfig = field(default_factory=FootprintConfig)
    costmap: CostmapConfig = field(default_factory=CostmapConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    dwa: DwaConfig = field(default_factory=DwaConfig)
    kinematics: KinematicsConfig = field(default_factory=KinematicsConfig)
    localisation: LocalisationConfig = field(default_factory=LocalisationConfig)
    mission: MissionConfig = field(default_factory=MissionConfig)

    def __post_init__(self):
        # DWA scores the footprint on the rolling window, whose outside reads unknown: a window
        # narrower than the robot blocks every motion (a 1 m window: 'stuck' after 10 s).
        diagonal_m = math.hypot(self.footprint.length_m, self.footprint.width_m)
        require(self.costmap.local_size_m >= diagonal_m,
                f"costmap local_size_m {self.costmap.local_size_m:g} is smaller than the footprint's diagonal "
                f"({diagonal_m:.2f} m): the local costmap must hold the robot")
        if self.costmap.inflation_radius_m < self.footprint.inscribed_radius_m:
            warnings.warn(_inflation_below_inscribed(self.costmap.inflation_radius_m, self.footprint.inscribed_radius_m,
                                                     self.planner.clearance_margin_m), stacklevel=3)


def _inflation_below_inscribed(inflation_m: float, inscribed_m: float, margin_m: float) -> str:
    """As Nav2's costmap warns: the inscribed cost then stops short of the footprint. Allowed, not
    refused: the paper's 0.3 m trials drive so; the global plan keeps its distance from obstacles
    all the same while clearance_margin_m > 0 (planners.traversable reads the distances)."""
    plan = (f"plans keep {inscribed_m + margin_m:.3g} m from obstacles by planner clearance_margin_m" if margin_m > 0
            else "with planner clearance_margin_m 0 plans may pass where the footprint collides")
    return (f"costmap inflation_radius_m {inflation_m:.3g} m is below the footprint's inscribed radius "
            f"{inscribed_m:.3g} m: the inflated cost does not cover the footprint ({plan})")
