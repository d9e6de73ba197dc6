"""Log-odds occupancy grid with bulk ray casting.

Cells are indexed by global integers `(floor(y / res), floor(x / res))`, so the array can grow in
any direction without resampling; `offset_rc` is the global index of array cell (0, 0). One
`integrate` call is one observation from one sensor position: free space is rasterised into a
window of the grid (one OpenCV polygon fill for the fan of all beams, the beams' own lines by a
compiled walker that sets OpenCV's pixels, `mapping.footprint`), hits are marked in the same
window, and one compiled pass gives each touched cell exactly one update, a hit winning over a
miss. Beside the log-odds the grid counts, per cell, the
observations that hit it and those that passed through it: a wall seen at a grazing angle or
from slightly inconsistent poses is passed through far more often than it is hit, and the counts
let the export keep it (`GridConfig.min_hit_share`) and let cleanup protect well-supported cells.

Memory: 8 bytes a cell (float32 log-odds, uint16 counts; a cell is observed where a count is not
zero). No count exceeds the observations integrated, so the counts widen to uint32 only once a
grid has taken 65535 of them; the export works in bands of rows, so it holds no temporary of the
whole grid.
"""

from __future__ import annotations

import math

import numpy as np

from datasets.records import LaserScan2D, OccupancyGrid
from mapping import raycast
from mapping.config import GridConfig
from mapping.errors import MappingError
from mapping.footprint import Footprint, rasterise
_GRAZING_NEIGHBOUR_M = 1.0  # returns farther apart along the scan lie on different surfaces
_BAND_CELLS = 1 << 20       # cells per band of rows in the whole-grid passes (about 20 MB of temporaries)


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def grazing_shortening_m(directions: np.ndarray, ends_xy: np.ndarray, returned: np.ndarray, resolution_m: float,
                         max_m: float) -> np.ndarray:
    """How much earlier each beam stops clearing: a beam meeting a surface at grazing angle a
    runs within one cell of it for `resolution_m / tan(a)` before its return, and would clear
    the surface's own cells there. The surface direction comes from the neighbouring returns.

    directions, ends_xy : (B, 2) in beam order; returned : (B,) bool. -> (B,) metres in [0, max_m].
    """
    out = np.zeros(len(directions))
    if max_m <= 0 or len(directions) < 3:
        return out
    prev_ok = np.r_[False, returned[:-1]] & returned
    next_ok = np.r_[returned[1:], False] & returned
    a = np.where(prev_ok[:, None], np.roll(ends_xy, 1, axis=0), ends_xy)
    b = np.where(next_ok[:, None], np.roll(ends_xy, -1, axis=0), ends_xy)
    tangent = b - a
    length = np.hypot(tangent[:, 0], tangent[:, 1])
    usable = (prev_ok | next_ok) & (length > 1e-9) & (length <= _GRAZING_NEIGHBOUR_M * (1 + (prev_ok & next_ok)))
    sin_a = np.abs(directions[:, 0] * tangent[:, 1] - directions[:, 1] * tangent[:, 0]) / np.maximum(length, 1e-9)
    cot_a = np.sqrt(np.clip(1.0 - sin_a ** 2, 0.0, 1.0)) / np.maximum(sin_a, 1e-6)
    out[usable] = np.minimum(resolution_m * cot_a[usable], max_m)
    return out


def _bands(rows: slice, cols: slice):
    """Bands of `rows` (slices) of about `_BAND_CELLS` cells of `cols` each."""
    step = max(1, _BAND_CELLS // max(cols.stop - cols.start, 1))
    for a in range(rows.start, rows.stop, step):
        yield slice(a, min(a + step, rows.stop))


def checked_observation(sensor_xy, angles_rad, free_ranges_m, hits_xy, max_free_range_m: float):
    """The inputs of `LogOddsGrid.integrate` checked: -> sensor_xy (2,), angles (B,), free ranges
    (B,) in [0, max_free_range_m] (NaN and inf: 0), finite hits (H, 2), all float64."""
    sensor_xy = np.asarray(sensor_xy, dtype=np.float64).reshape(2)
    if not np.isfinite(sensor_xy).all():
        raise MappingError(f"sensor position must be finite, got {sensor_xy.tolist()}")
    angles = np.asarray(angles_rad, dtype=np.float64).reshape(-1)
    free = np.asarray(free_ranges_m, dtype=np.float64).reshape(-1)
    if angles.shape != free.shape:
        raise MappingError(f"angles ({angles.size}) and free ranges ({free.size}) differ in length")
    free = np.clip(np.where(np.isfinite(free), free, 0.0), 0.0, max_free_range_m)  # -inf too: clipped to 0
    hits = np.zeros((0, 2)) if hits_xy is None else np.asarray(hits_xy, dtype=np.float64).reshape(-1, 2)
    finite = np.isfinite(hits[:, 0]) & np.isfinite(hits[:, 1])  # column-wise: a reduction along rows costs 20x
    return sensor_xy, angles, free, hits if finite.all() else hits[finite]


class LogOddsGrid:
    """A growing (H, W) float32 log-odds grid in one world frame (metres, x right, y up)."""

    def __init__(self, config: GridConfig | None = None, frame: str = "odom"):
        self.config = config or GridConfig()
        self.frame = frame
        self.log_odds = np.zeros((0, 0), dtype=np.float32)
        self.hits = np.zeros((0, 0), dtype=np.uint16)    # observations that hit each cell
        self.misses = np.zeros((0, 0), dtype=np.uint16)  # observations that passed through it
        self.offset_rc = np.zeros(2, dtype=np.int64)
        self.observations = 0  # integrated so far: no count exceeds it
        self.rays_cast = 0
        self.hits_inserted = 0

    @property
    def resolution_m(self) -> float:
        return self.config.resolution_m

    @property
    def observed(self) -> np.ndarray:
        """(H, W) bool: the cells some observation hit or passed through."""
        return (self.hits != 0) | (self.misses != 0)

    def _widen_counts(self, observations: int) -> None:
        """Counts that `observations` could overflow become uint32 (the values unchanged)."""
        if observations > np.iinfo(self.hits.dtype).max:
            self.hits, self.misses = self.hits.astype(np.uint32), self.misses.astype(np.uint32)

    # --- geometry -------------------------------------------------------------------------
    def global_cells(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) metres -> (N, 2) int64 global (row, col)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return np.floor(xy[:, ::-1] / self.resolution_m).astype(np.int64)

    def _ensure(self, lo_rc: np.ndarray, hi_rc: np.ndarray) -> None:
        """Grow the arrays so that global cells lo_rc..hi_rc (inclusive) exist."""
        h, w = self.log_odds.shape
        if h and w:
            cur_lo, cur_hi = self.offset_rc, self.offset_rc + np.array([h - 1, w - 1])
            if (lo_rc >= cur_lo).all() and (hi_rc <= cur_hi).all():
                return
        else:
            cur_lo, cur_hi = lo_rc, hi_rc
        margin = max(int(math.ceil(self.config.grow_margin_m / self.resolution_m)), 1)
        new_lo = np.where(lo_rc < cur_lo, lo_rc - margin, cur_lo) if h else lo_rc - margin
        new_hi = np.where(hi_rc > cur_hi, hi_rc + margin, cur_hi) if h else hi_rc + margin
        shape = tuple(int(v) for v in new_hi - new_lo + 1)
        r0, c0 = (self.offset_rc - new_lo).astype(int) if h and w else (0, 0)
        for name in ("log_odds", "hits", "misses"):  # one at a time: one old array beside the new ones
            old = getattr(self, name)
            grown = np.zeros(shape, dtype=old.dtype)
            grown[r0:r0 + h, c0:c0 + w] = old
            setattr(self, name, grown)
            del old, grown
        self.offset_rc = new_lo.astype(np.int64)

    # --- updates ----------------------------------------------------------------------------
    def integrate(self, sensor_xy, angles_rad, free_ranges_m, hits_xy=None,
                  miss_log_odds: float | None = None) -> None:
        """One observation from `sensor_xy` (2,) metres.

        angles_rad : (B,) world-frame beam directions.  free_ranges_m : (B,) how far each beam
        clears free space (0 or NaN: not at all), capped at `max_free_range_m`.
        hits_xy : (H, 2) occupied endpoints.  miss_log_odds : the weight of this observation's
        misses (default: the config's).
        """
        sensor_xy, angles, free, hits = checked_observation(sensor_xy, angles_rad, free_ranges_m, hits_xy,
                                                            self.config.max_free_range_m)
        self.integrate_cells(sensor_xy, angles, free, self.global_cells(hits), miss_log_odds)

    def integrate_cells(self, sensor_xy: np.ndarray, angles: np.ndarray, free: np.ndarray, hit_cells: np.ndarray,
                        miss_log_odds: float | None = None) -> None:
        """`integrate` with checked inputs and the hits as global cells (H, 2) int64 (row, col),
        one per endpoint (a cell may repeat)."""
        self.apply_footprint(rasterise(self.config, sensor_xy, angles, free, hit_cells), miss_log_odds)

    def apply_footprint(self, footprint: Footprint, miss_log_odds: float | None = None) -> None:
        """One rasterised observation (`footprint.rasterise`): each of its cells updated once,
        a hit by `hit_log_odds`, a miss by `miss_log_odds` (default: the config's)."""
        cfg = self.config
        self._ensure(footprint.lo_rc, footprint.hi_rc)
        self._widen_counts(self.observations + 1)
        r0, c0 = (footprint.lo_rc - self.offset_rc).astype(int)
        miss = cfg.miss_log_odds if miss_log_odds is None else miss_log_odds
        raycast.apply_runs(footprint.miss_runs, footprint.hit_rc, self.log_odds, self.hits, self.misses, r0, c0,
                           miss, cfg.hit_log_odds, cfg.min_log_odds, cfg.max_log_odds)
        self.observations += 1
        self.rays_cast += footprint.rays
        self.hits_inserted += footprint.hits

    def insert_laser_scan(self, scan: LaserScan2D, T_world_sensor: np.ndarray) -> None:
        """A planar scan taken at `T_world_sensor` (4, 4); only its position and yaw are used."""
        cfg = self.config
        T = np.asarray(T_world_sensor, dtype=np.float64)
        yaw = math.atan2(T[1, 0], T[0, 0])
        # REP 117: NaN is an erroneous reading and -inf an object too close; neither says the way
        # is free, so only the other beams without a return clear no_return_clear_m.
        measured = ~np.isnan(scan.ranges_m) & (scan.ranges_m != -np.inf)
        angles = scan.angles_rad[measured] + yaw
        ranges = scan.ranges_m[measured]
        returned = scan.valid_mask()[measured] & (ranges <= cfg.max_range_m)
        directions = np.column_stack([np.cos(angles), np.sin(angles)])
        ends = T[:2, 3] + np.where(returned, ranges, 0.0)[:, None] * directions
        early = grazing_shortening_m(directions, ends, returned, self.resolution_m, cfg.grazing_max_m)
        free = np.where(returned, ranges - self.resolution_m - early, cfg.no_return_clear_m)
        self.integrate(T[:2, 3], angles, free, ends[returned])

    def merge(self, other: "LogOddsGrid") -> None:
        """Add the evidence of `other` (same resolution) into this grid, as if its observations
        had been integrated here (up to clamping order)."""
        if other.resolution_m != self.resolution_m:
            raise MappingError(f"cannot merge grids of {other.resolution_m} m and {self.resolution_m} m cells")
        if other._observed_span() is None:
            return
        lo = other.offset_rc
        hi = other.offset_rc + np.array(other.log_odds.shape) - 1
        self._ensure(lo, hi)
        self._widen_counts(self.observations + other.observations)
        r0, c0 = (lo - self.offset_rc).astype(int)
        h, w = other.log_odds.shape
        window = self.log_odds[r0:r0 + h, c0:c0 + w]
        window += other.log_odds
        np.clip(window, self.config.min_log_odds, self.config.max_log_odds, out=window)
        self.hits[r0:r0 + h, c0:c0 + w] += other.hits
        self.misses[r0:r0 + h, c0:c0 + w] += other.misses
        self.observations += other.observations
        self.rays_cast += other.rays_cast
        self.hits_inserted += other.hits_inserted

    # --- export -----------------------------------------------------------------------------
    def _observed_span(self) -> tuple[slice, slice] | None:
        """The rows and columns that hold observed cells, band by band (None: no cell)."""
        h, w = self.log_odds.shape
        rows, cols = np.zeros(h, bool), np.zeros(w, bool)
        for band in _bands(slice(0, h), slice(0, w)):
            seen = (self.hits[band] != 0) | (self.misses[band] != 0)
            rows[band] = seen.any(axis=1)
            cols |= seen.any(axis=0)
        if not rows.any():
            return None
        r, c = np.flatnonzero(rows), np.flatnonzero(cols)
        return slice(int(r[0]), int(r[-1]) + 1), slice(int(c[0]), int(c[-1]) + 1)

    def _crop(self, border_cells: int) -> tuple[slice, slice]:
        """The observed cells plus `border_cells`, as array slices."""
        span = self._observed_span()
        if span is None:
            raise MappingError("the grid has no observed cells: no scan reached it")
        (rows, cols), (h, w) = span, self.log_odds.shape
        return (slice(max(rows.start - border_cells, 0), min(rows.stop + border_cells, h)),
                slice(max(cols.start - border_cells, 0), min(cols.stop + border_cells, w)))

    def _classes(self, rows: slice, cols: slice, share: float) -> tuple[np.ndarray, np.ndarray]:
        """Trinary classes (H, W) int8 of the cells `rows`, `cols` and the cells among them occupied
        through the hit-share rule alone (H, W) bool, band by band."""
        cfg = self.config
        free_lo, occupied_lo = _logit(cfg.free_probability), _logit(cfg.occupied_probability)
        shape = (rows.stop - rows.start, cols.stop - cols.start)
        data = np.full(shape, OccupancyGrid.UNKNOWN, dtype=np.int8)
        weak = np.zeros(shape, dtype=bool)
        for band in _bands(rows, cols):
            lo, hits, misses = self.log_odds[band, cols], self.hits[band, cols], self.misses[band, cols]
            out = data[band.start - rows.start:band.stop - rows.start]
            seen = (hits != 0) | (misses != 0)
            out[seen & (lo < free_lo)] = OccupancyGrid.FREE
            by_log_odds = seen & (lo > occupied_lo)
            out[by_log_odds] = OccupancyGrid.OCCUPIED
            if share < 1.0:
                total = hits.astype(np.int64) + misses
                by_share = (hits >= cfg.min_hits) & (hits >= share * total)
                out[by_share] = OccupancyGrid.OCCUPIED
                weak[band.start - rows.start:band.stop - rows.start] = by_share & ~by_log_odds
        return data, weak

    def _origin_xy(self, rows: slice, cols: slice) -> tuple[float, float]:
        return ((self.offset_rc[1] + cols.start) * self.resolution_m, (self.offset_rc[0] + rows.start) * self.resolution_m)

    def to_occupancy_grid(self, border_cells: int = 10, min_hit_share: float | None = None) -> OccupancyGrid:
        """Trinary grid (-1 / 0 / 100) cropped to the observed cells plus `border_cells`.

        Occupied: log-odds above the occupied threshold, or hit at least `min_hits` times in at
        least `min_hit_share` of its observations (default: the config's; 1.0: log-odds only).
        """
        return self.export(border_cells, min_hit_share)[0]

    def export(self, border_cells: int = 10, min_hit_share: float | None = None
               ) -> tuple[OccupancyGrid, np.ndarray, np.ndarray]:
        """`to_occupancy_grid`, `hit_counts` and `weak_cells` in one pass over the grid."""
        share = self.config.min_hit_share if min_hit_share is None else min_hit_share
        rows, cols = self._crop(border_cells)
        data, weak = self._classes(rows, cols, share)
        grid = OccupancyGrid(data, self.resolution_m, self._origin_xy(rows, cols), self.frame)
        return grid, self.hits[rows, cols].copy(), weak

    def hit_counts(self, border_cells: int = 10) -> np.ndarray:
        """(H, W) uint16 (uint32 past 65535 observations) observations that hit each cell, on the
        crop of `to_occupancy_grid`."""
        rows, cols = self._crop(border_cells)
        return self.hits[rows, cols].copy()

    def weak_cells(self, border_cells: int = 10, min_hit_share: float | None = None) -> np.ndarray:
        """(H, W) bool, on the crop of `to_occupancy_grid`: the cells occupied through the
        hit-share rule alone (the log-odds do not call them occupied)."""
        return self.export(border_cells, min_hit_share)[2]

    def release(self) -> None:
        """Drop the cells of a grid exported for the last time (its counters stay, for the summary)."""
        for name in ("log_odds", "hits", "misses"):
            setattr(self, name, np.zeros((0, 0), dtype=getattr(self, name).dtype))
