"""Settings of grid building, 3D-to-2D projection and map cleanup; the defaults document the system."""

from __future__ import annotations

from dataclasses import dataclass, field

from datasets.config import require


@dataclass
class GridConfig:
    """Log-odds occupancy grid and ray casting.

    Free space of one observation is the fan between consecutive beams (each wedge filled up to
    the nearer of its two ranges, so depth edges never clear what lies behind a near return) plus
    the line of each beam, all stopping one cell short of the return. Wedges between beams more
    than `max_beam_gap_deg` apart are left alone. A cell is updated at most once per observation,
    and a hit wins over a miss.
    """

    resolution_m: float = 0.05
    hit_log_odds: float = 0.85          # ln(0.7 / 0.3)
    miss_log_odds: float = -0.2         # misses weigh less than hits: grazing rays must not erase walls
    # Wide clamps: a cell's verdict is the hit share of its observations, whatever their order;
    # tight clamps make the map forget and its walls depend on the scan rate.
    min_log_odds: float = -10.0
    max_log_odds: float = 10.0
    occupied_probability: float = 0.65  # export: occupied above (one hit), free below (four misses)
    free_probability: float = 0.35
    max_range_m: float = 25.0           # returns farther away count as no-return beams
    max_free_range_m: float = 15.0      # free space is cleared at most this far from the sensor
    no_return_clear_m: float = 3.0      # a beam without return clears this far (0: not at all)
    max_beam_gap_deg: float = 2.0
    grow_margin_m: float = 10.0         # the grid grows in steps of at least this much

    def __post_init__(self):
        require(self.resolution_m > 0, "grid resolution_m must be positive")
        require(self.hit_log_odds > 0, "grid hit_log_odds must be positive")
        require(self.miss_log_odds < 0, "grid miss_log_odds must be negative")
        require(self.min_log_odds < 0 < self.max_log_odds, "grid min_log_odds < 0 < max_log_odds required")
        require(0 < self.free_probability < 0.5 < self.occupied_probability < 1,
                "grid probabilities must satisfy 0 < free_probability < 0.5 < occupied_probability < 1")
        require(self.max_range_m > 0 and self.max_free_range_m > 0, "grid ranges must be positive")
        require(self.no_return_clear_m >= 0, "grid no_return_clear_m must not be negative")
        require(self.max_beam_gap_deg > 0, "grid max_beam_gap_deg must be positive")
        require(self.grow_margin_m >= 0, "grid grow_margin_m must not be negative")


@dataclass
class ProjectionConfig:
    """3D points to 2D: the obstacle band above the local ground.

    The ground is estimated per scan on a coarse grid: the `ground_percentile` of z per cell,
    cells that rise more steeply than `max_ground_slope` above a nearby cell (or above the
    ground under the robot, `base_height_m` below base_link) are rejected, and the gaps are filled
    from the nearest accepted cell and smoothed. A point between `min_height_m` and
    `max_height_m` above that ground is an obstacle; one below `ground_tolerance_m` is a ground
    return and marks free space. Free-space rays go to one endpoint per `azimuth_bin_deg` bin:
    the nearest obstacle point, else the farthest ground return; every obstacle point is a hit.
    """

    min_height_m: float = 0.2
    max_height_m: float = 2.0
    ground_tolerance_m: float = 0.1
    ground_cell_m: float = 0.5
    ground_percentile: float = 10.0
    ground_min_points: int = 1
    ground_sample_points: int = 8000    # the ground is estimated from at most this many points
    max_ground_slope: float = 0.25      # rise over run
    ground_slope_tolerance_m: float = 0.1
    ground_window_cells: int = 3
    base_height_m: float = 0.0          # base_link above the ground under the robot
    azimuth_bin_deg: float = 0.25
    min_range_m: float = 0.3            # closer returns are the robot itself
    # A 3D beam crosses the band at one height only: its miss is weaker evidence of a free column
    # than a planar beam's (GridConfig.miss_log_odds), while a hit anywhere in the band is an obstacle.
    miss_log_odds: float = -0.1

    def __post_init__(self):
        require(0 <= self.min_height_m < self.max_height_m, "projection needs 0 <= min_height_m < max_height_m")
        require(0 < self.ground_tolerance_m <= self.min_height_m or self.min_height_m == 0,
                "projection ground_tolerance_m must be positive and at most min_height_m")
        require(self.ground_cell_m > 0, "projection ground_cell_m must be positive")
        require(0 <= self.ground_percentile <= 100, "projection ground_percentile must be in [0, 100]")
        require(self.ground_min_points >= 1, "projection ground_min_points must be at least 1")
        require(self.ground_sample_points >= 100, "projection ground_sample_points must be at least 100")
        require(self.max_ground_slope > 0, "projection max_ground_slope must be positive")
        require(self.ground_window_cells >= 1, "projection ground_window_cells must be at least 1")
        require(self.azimuth_bin_deg > 0, "projection azimuth_bin_deg must be positive")
        require(self.min_range_m >= 0, "projection min_range_m must not be negative")
        require(self.miss_log_odds < 0, "projection miss_log_odds must be negative")


BOUNDARY_MODES = ("none", "explored", "reachable")
OUTSIDE_VALUES = ("unknown", "occupied")


@dataclass
class CleanupConfig:
    """Grid-to-grid cleanup passes, in this order; a pass with size 0 (or mode none) is off.

    The passes repeat until a round changes nothing (at most `max_rounds`), so cleaning a
    cleaned map changes nothing.
    """

    speckle_max_cells: int = 2           # occupied clusters (8-connected) this small are removed
    unknown_island_max_cells: int = 400  # unknown pockets enclosed by free space become free
    gap_close_m: float = 0.15            # gaps in structure up to this wide are closed
    leak_width_m: float = 0.25           # free spurs narrower than this become unknown
    boundary: str = "reachable"          # none, explored or reachable (from the trajectory)
    outside: str = "unknown"             # what lies outside the boundary becomes: unknown or occupied
    boundary_margin_m: float = 0.15      # structure this close to the region stays inside it
    polygons_path: str | None = None     # keep-out / keep-in polygons (YAML or GeoJSON), map frame
    max_rounds: int = 5

    def __post_init__(self):
        require(self.speckle_max_cells >= 0, "cleanup speckle_max_cells must not be negative")
        require(self.unknown_island_max_cells >= 0, "cleanup unknown_island_max_cells must not be negative")
        require(self.gap_close_m >= 0, "cleanup gap_close_m must not be negative")
        require(self.leak_width_m >= 0, "cleanup leak_width_m must not be negative")
        require(self.boundary in BOUNDARY_MODES, f"cleanup boundary must be one of {', '.join(BOUNDARY_MODES)}")
        require(self.outside in OUTSIDE_VALUES, f"cleanup outside must be one of {', '.join(OUTSIDE_VALUES)}")
        require(self.boundary_margin_m >= 0, "cleanup boundary_margin_m must not be negative")
        require(self.max_rounds >= 1, "cleanup max_rounds must be at least 1")


@dataclass
class MappingConfig:
    """Everything `orchard-map` and `orchard-clean-map` need to build and clean a grid."""

    grid: GridConfig = field(default_factory=GridConfig)
    projection: ProjectionConfig = field(default_factory=ProjectionConfig)
    cleanup: CleanupConfig = field(default_factory=CleanupConfig)
