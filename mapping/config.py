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
    and a hit wins over a miss; hits and misses are also counted per cell.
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
    # A planar return is a surface at the scan plane: a cell hit in at least `min_hit_share` of
    # the observations that reached it (and at least `min_hits` times) is occupied whatever the
    # log-odds say (1.0: log-odds only). Held out, every other scan of Intel / FR079 lands next to
    # an occupied cell 99.17 / 99.93 % of the time (as often as on a map of every endpoint), against
    # 96.9 / 95.9 % from the log-odds alone. Projected 3D scans use ProjectionConfig.min_hit_share.
    min_hit_share: float = 0.003
    min_hits: int = 1
    # Remedies measured and left off (see benchmarks/mapping_endpoints.py): not clearing the cells
    # within `endpoint_guard_cells` of an endpoint of the same scan, and ending the free space of a
    # beam that glances off a surface up to `grazing_max_m` earlier.
    endpoint_guard_cells: int = 0
    grazing_max_m: float = 0.0

    def __post_init__(self):
        require(self.resolution_m > 0, "grid resolution_m must be positive")
        require(self.hit_log_odds > 0, "grid hit_log_odds must be positive")
        require(self.miss_log_odds < 0, "grid miss_log_odds must be negative")
        require(self.min_log_odds < 0 < self.max_log_odds, "grid min_log_odds < 0 < max_log_odds required")
        require(0 < self.free_probability < 0.5 < self.occupied_probability < 1,
                "grid probabilities must satisfy 0 < free_probability < 0.5 < occupied_probability < 1")
        require(self.max_range_m > 0 and self.max_free_range_m > 0, "grid ranges must be positive")
        # A cell wider than a tenth of the farthest return mapped leaves a scan under 20 cells across:
        # no trunk, row or wall could show.
        require(self.resolution_m <= self.max_range_m / 10,
                f"grid resolution_m {self.resolution_m:g} is coarser than a tenth of max_range_m {self.max_range_m:g} "
                f"(a scan would span under 20 cells, too few to map anything): use {self.max_range_m / 10:g} m or finer")
        require(self.no_return_clear_m >= 0, "grid no_return_clear_m must not be negative")
        require(self.max_beam_gap_deg > 0, "grid max_beam_gap_deg must be positive")
        require(self.grow_margin_m >= 0, "grid grow_margin_m must not be negative")
        require(self.endpoint_guard_cells >= 0, "grid endpoint_guard_cells must not be negative")
        require(self.grazing_max_m >= 0, "grid grazing_max_m must not be negative")
        require(0 < self.min_hit_share <= 1, "grid min_hit_share must be in (0, 1]")
        require(self.min_hits >= 1, "grid min_hits must be at least 1")


@dataclass
class ProjectionConfig:
    """3D points to 2D: the obstacle band above the local ground.

    The ground is estimated per scan on a coarse grid: the `ground_percentile` of z per cell,
    cells that rise more steeply than `max_ground_slope` above a nearby cell (or above the
    ground under the robot, `base_height_m` below base_link) are rejected, so are accepted cells
    that stand so above an accepted cell up to `ground_island_window_cells` away, and the gaps are filled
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
    # Accepted cells are compared with the accepted cells up to this many away too (5 m; at most
    # ground_window_cells: not at all): a canopy seen from above (a LiDAR on a 2.65 m mast, the
    # ground under and beside the canopy hidden by it) meets the ground of a lane. Without it the
    # canopy's top passed for ground and the canopy came into the band: occupied precision 0.53
    # (30 s orchard-rows, seed 1, ground-truth poses; with it 0.996, the level mount's F1 0.921 -> 0.927).
    ground_island_window_cells: int = 10
    base_height_m: float = 0.0          # base_link above the ground under the robot
    azimuth_bin_deg: float = 0.25
    min_range_m: float = 0.3            # closer returns are the robot itself
    # A 3D beam crosses the band at one height only: its miss is weaker evidence of a free column
    # than a planar beam's (GridConfig.miss_log_odds), while a hit anywhere in the band is an obstacle.
    miss_log_odds: float = -0.1
    # The hit-share rule of GridConfig, for projected scans: off, because a projected hit comes
    # through an estimated ground and stray ones are common (on the simulated orchard, a share of
    # 0.01 takes occupied precision from 0.976 to 0.919 and free accuracy from 0.989 to 0.986).
    min_hit_share: float = 1.0

    def __post_init__(self):
        require(0 < self.min_hit_share <= 1, "projection min_hit_share must be in (0, 1]")
        require(0 <= self.min_height_m < self.max_height_m, "projection needs 0 <= min_height_m < max_height_m")
        require(0 < self.ground_tolerance_m <= self.min_height_m or self.min_height_m == 0,
                "projection ground_tolerance_m must be positive and at most min_height_m")
        require(self.ground_cell_m > 0, "projection ground_cell_m must be positive")
        require(0 <= self.ground_percentile <= 100, "projection ground_percentile must be in [0, 100]")
        require(self.ground_min_points >= 1, "projection ground_min_points must be at least 1")
        require(self.ground_sample_points >= 100, "projection ground_sample_points must be at least 100")
        require(self.max_ground_slope > 0, "projection max_ground_slope must be positive")
        require(self.ground_window_cells >= 1, "projection ground_window_cells must be at least 1")
        require(self.ground_island_window_cells >= 0, "projection ground_island_window_cells must not be negative")
        require(self.azimuth_bin_deg > 0, "projection azimuth_bin_deg must be positive")
        require(self.min_range_m >= 0, "projection min_range_m must not be negative")
        require(self.miss_log_odds < 0, "projection miss_log_odds must be negative")


@dataclass
class RowConfig:
    """Tree-row detection (`mapping.rows`): straight parallel rows of trunk-sized blobs."""

    max_tree_m: float = 2.5             # blobs at most this wide can be trees (trunk and low canopy) ...
    min_tree_area_m2: float = 0.03      # ... and rows are found from blobs at least this large (3 x 3 cells: 0.0225)
    min_spacing_m: float = 1.0          # tree spacing along a row, bounds
    max_spacing_m: float = 8.0
    tree_tolerance_m: float = 0.5       # a tree's blob centre lies this close to its lattice position along the row
    across_tolerance_m: float = 0.4     # ... and to the row line across it (at least; see below)
    # On a built map a row's blobs scatter more across it (canopy pieces, pose error): the across
    # tolerance grows to this many robust standard deviations of the measured scatter, at most
    # this share of the distance between rows.
    across_sigmas: float = 2.5
    max_across_share: float = 0.25
    spacing_tolerance: float = 0.3      # gaps between trees are whole spacings to within this share
    # The rows of one block share a tree spacing to within this share: a row measured at a fraction
    # of the others' spacing holds canopy pieces between its trees, and is found again at theirs.
    same_spacing_tolerance: float = 0.15
    min_trees: int = 4                  # a row has at least this many trees
    min_tree_share: float = 0.5         # of its lattice positions, at least this share hold a tree
    max_missing_trees: int = 3          # a row ends after this many missing trees in a row
    min_rows: int = 2                   # fewer rows: not an orchard (the orchard rule does not fire)
    min_on_row_share: float = 0.5       # ... nor when the rows hold less of the block's tree-sized blobs (weighted)
    direction_bin_deg: float = 1.0
    headland_m: float = 4.0             # the block the rows span, grown by this: its lanes and headlands

    def __post_init__(self):
        require(self.max_tree_m > 0, "rows max_tree_m must be positive")
        require(self.min_tree_area_m2 >= 0, "rows min_tree_area_m2 must not be negative")
        require(0 < self.min_spacing_m < self.max_spacing_m, "rows need 0 < min_spacing_m < max_spacing_m")
        require(self.tree_tolerance_m > 0 and self.across_tolerance_m > 0, "rows tolerances must be positive")
        require(self.across_sigmas > 0, "rows across_sigmas must be positive")
        require(0 < self.max_across_share < 0.5, "rows max_across_share must be in (0, 0.5)")
        require(0 < self.spacing_tolerance < 0.5, "rows spacing_tolerance must be in (0, 0.5)")
        require(0 < self.same_spacing_tolerance < 0.5, "rows same_spacing_tolerance must be in (0, 0.5)")
        require(self.min_trees >= 3, "rows min_trees must be at least 3")
        require(0 < self.min_tree_share <= 1, "rows min_tree_share must be in (0, 1]")
        require(self.max_missing_trees >= 0, "rows max_missing_trees must not be negative")
        require(self.min_rows >= 1, "rows min_rows must be at least 1")
        require(0 <= self.min_on_row_share <= 1, "rows min_on_row_share must be in [0, 1]")
        require(self.direction_bin_deg > 0, "rows direction_bin_deg must be positive")
        require(self.headland_m >= 0, "rows headland_m must not be negative")


BOUNDARY_MODES = ("none", "explored", "reachable")
OUTSIDE_VALUES = ("unknown", "occupied")


@dataclass
class CleanupConfig:
    """Grid-to-grid cleanup passes, in this order; a pass with size 0 (or mode none) is off.

    The passes repeat until a round changes nothing (at most `max_rounds`), so cleaning a
    cleaned map changes nothing.
    """

    speckle_max_cells: int = 2           # occupied clusters (8-connected) this small are removed
    # In an orchard (tree rows found), small blobs in its lanes and headlands are removed too:
    # at most `lane_blob_max_m` across, off every row, farther than `lane_clearance_m` from
    # other structure. Without rows (a generic site) this pass does nothing.
    orchard: bool = True
    lane_blob_max_m: float = 0.15
    lane_clearance_m: float = 0.3
    rows: RowConfig = field(default_factory=RowConfig)
    # With hit counts (from the pipeline): a blob with a cell hit this often is never removed.
    protect_hits: int = 20
    unknown_island_max_cells: int = 400  # unknown pockets enclosed by free space become free
    gap_close_m: float = 0.15            # gaps in structure up to this wide are closed
    leak_width_m: float = 0.25           # free spurs narrower than this become unknown
    boundary: str = "reachable"          # none, explored or reachable (from the trajectory)
    outside: str = "unknown"             # what lies outside the boundary becomes: unknown or occupied
    boundary_margin_m: float = 0.15      # structure this close to the region stays inside it
    polygons_path: str | None = None     # keep-out / keep-in polygons (YAML or GeoJSON), map frame
    max_rounds: int = 5
    # The metre-scale passes (rows, lane blobs, gaps, leaks, boundary) judge a finer map on a
    # working grid of whole cells at most this fine, and carry their decisions to its cells:
    # their cost then grows with the map's area, not its cells (a 1 mm map has 2500 per 5 cm cell).
    work_resolution_m: float = 0.05

    def __post_init__(self):
        require(self.work_resolution_m > 0, "cleanup work_resolution_m must be positive")
        require(self.speckle_max_cells >= 0, "cleanup speckle_max_cells must not be negative")
        require(self.lane_blob_max_m >= 0, "cleanup lane_blob_max_m must not be negative")
        require(self.lane_clearance_m >= 0, "cleanup lane_clearance_m must not be negative")
        require(self.protect_hits >= 1, "cleanup protect_hits must be at least 1")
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
