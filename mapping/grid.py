"""Log-odds occupancy grid with bulk ray casting.

Cells are indexed by global integers `(floor(y / res), floor(x / res))`, so the grid can grow in
any direction without resampling; a tile holds the cells whose indices share their high bits. One
`integrate` call is one observation from one sensor position: free space is rasterised into a
window of the grid (one OpenCV polygon fill for the fan of all beams, the beams' own lines by a
compiled walker that sets OpenCV's pixels, `mapping.footprint`), hits are marked in the same
window, and one compiled pass gives each touched cell exactly one update, a hit winning over a
miss. Beside the log-odds the grid counts, per cell, the
observations that hit it and those that passed through it: a wall seen at a grazing angle or
from slightly inconsistent poses is passed through far more often than it is hit, and the counts
let the export keep it (`GridConfig.min_hit_share`) and let cleanup protect well-supported cells.

Memory: the cells are held in tiles of TILE x TILE (`mapping.tile_pool`), over the window of each
observation, in mappings of their own from which the system gives a page (1024 cells) only where a
cell is first written: the grid holds about the cells that were seen, and no margin beside them,
at 8 bytes a cell (float32 log-odds, uint16 counts; a cell is observed where a count is not zero). No count
exceeds the observations integrated, so the counts widen to uint32 only once a grid has taken
65535 of them; the export works tile by tile, so it holds no temporary of the whole grid, and the
last export gives each tile back once its cells are in the map.
"""

from __future__ import annotations

import math

import numpy as np

from datasets.records import LaserScan2D, OccupancyGrid
from mapping import raycast
from mapping.config import GridConfig
from mapping.errors import MappingError
from mapping.footprint import Footprint, rasterise
from mapping.tile_pool import CHUNK_TILES, TILE, TILE_SHIFT, TilePool

_GRAZING_NEIGHBOUR_M = 1.0  # returns farther apart along the scan lie on different surfaces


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
    """A log-odds grid in one world frame (metres, x right, y up), unbounded: its cells are held in
    tiles allocated where observations fall."""

    def __init__(self, config: GridConfig | None = None, frame: str = "odom"):
        self.config = config or GridConfig()
        self.frame = frame
        self._pool = TilePool()
        self._index = np.full((0, 0), -1, dtype=np.int32)      # tile id of each global tile (-1: none)
        self._index_first = np.zeros(2, dtype=np.int64)         # the global tile of _index[0, 0]
        self.observations = 0  # integrated so far: no count exceeds it
        self.rays_cast = 0
        self.hits_inserted = 0

    @property
    def resolution_m(self) -> float:
        return self.config.resolution_m

    @property
    def nbytes(self) -> int:
        """Bytes held by the tiles' cells (at most: a page never written is not taken)."""
        return self._pool.nbytes

    @property
    def cell_bytes(self) -> int:
        """Bytes a written cell takes (8 until the counts widen)."""
        return self._pool.cell_bytes

    def _widen_counts(self, observations: int) -> None:
        """Counts that `observations` could overflow become uint32 (the values unchanged), a chunk of tiles at a time."""
        if observations > np.iinfo(self._pool.count_dtype).max:
            self._pool = self._pool.widened()

    # --- geometry -------------------------------------------------------------------------
    def global_cells(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) metres -> (N, 2) int64 global (row, col)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return np.floor(xy[:, ::-1] / self.resolution_m).astype(np.int64)

    def _index_tiles(self, first: np.ndarray, last: np.ndarray) -> None:
        """Grow the tile index so that global tiles first..last (inclusive) have an entry; it grows
        by at least grow_margin_m where it must (it holds 4 bytes a tile)."""
        h, w = self._index.shape
        cur_first, cur_last = self._index_first, self._index_first + np.array([h - 1, w - 1])
        if h and (first >= cur_first).all() and (last <= cur_last).all():
            return
        margin = int(math.ceil(self.config.grow_margin_m / self.resolution_m)) >> TILE_SHIFT
        new_first = np.where(first < cur_first, first - margin, cur_first) if h else first - margin
        new_last = np.where(last > cur_last, last + margin, cur_last) if h else last + margin
        index = np.full(tuple(int(v) for v in new_last - new_first + 1), -1, dtype=np.int32)
        r0, c0 = (cur_first - new_first).astype(int)
        index[r0:r0 + h, c0:c0 + w] = self._index
        self._index, self._index_first = index, new_first.astype(np.int64)

    def _tiles_of(self, first: np.ndarray, last: np.ndarray) -> np.ndarray:
        """The ids (h, w) of global tiles first..last (inclusive), a view of the index, allocated where missing."""
        self._index_tiles(first, last)
        (r0, c0), (r1, c1) = first - self._index_first, last - self._index_first + 1
        window = self._index[r0:r1, c0:c1]
        missing = window < 0
        if missing.any():
            window[missing] = self._pool.add(int(missing.sum()))
        return window

    def _live_tiles(self) -> tuple[np.ndarray, np.ndarray]:
        """The allocated tiles' ids (T,) and global first cells (T, 2) int64, row by row of tiles."""
        where = np.argwhere(self._index >= 0)
        return self._index[where[:, 0], where[:, 1]], (where + self._index_first) << TILE_SHIFT

    def cells(self, first_rc, shape) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The log-odds, hits and misses (H, W) of the global cells from `first_rc` (row, col), as
        dense copies (zero where no tile is allocated): for a look at a window, not the whole grid."""
        first_rc = np.asarray(first_rc, np.int64)
        out = [np.zeros(tuple(shape), np.float32), np.zeros(tuple(shape), self._pool.count_dtype),
               np.zeros(tuple(shape), self._pool.count_dtype)]
        for tile, tile_first in zip(*self._live_tiles()):
            lo = np.maximum(tile_first, first_rc)
            hi = np.minimum(tile_first + TILE, first_rc + np.asarray(shape))
            if (hi <= lo).any():
                continue
            src = (slice(lo[0] - tile_first[0], hi[0] - tile_first[0]), slice(lo[1] - tile_first[1], hi[1] - tile_first[1]))
            dst = (slice(lo[0] - first_rc[0], hi[0] - first_rc[0]), slice(lo[1] - first_rc[1], hi[1] - first_rc[1]))
            for array, cells in zip(out, self._pool.cells(tile)):
                array[dst] = cells[src]
        return out[0], out[1], out[2]

    # Dense copies of the allocated tiles' bounding box, for looking at small grids.
    @property
    def offset_rc(self) -> np.ndarray:
        """The global (row, col) of cell (0, 0) of `log_odds`, `hits`, `misses` and `observed`."""
        ids, first = self._live_tiles()
        return first.min(axis=0) if len(ids) else np.zeros(2, np.int64)

    def _dense(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        ids, first = self._live_tiles()
        lo = first.min(axis=0) if len(ids) else np.zeros(2, np.int64)
        arrays = self.cells(lo, first.max(axis=0) + TILE - lo if len(ids) else (0, 0))
        for a in arrays:
            a.flags.writeable = False  # copies: a write would change nothing
        return arrays

    @property
    def log_odds(self) -> np.ndarray:
        return self._dense()[0]

    @property
    def hits(self) -> np.ndarray:
        """Observations that hit each cell."""
        return self._dense()[1]

    @property
    def misses(self) -> np.ndarray:
        """Observations that passed through each cell."""
        return self._dense()[2]

    @property
    def observed(self) -> np.ndarray:
        """The cells some observation hit or passed through."""
        _, hits, misses = self._dense()
        return (hits != 0) | (misses != 0)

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
        self._widen_counts(self.observations + 1)
        miss = cfg.miss_log_odds if miss_log_odds is None else miss_log_odds
        # Every tile of the window is allocated: one never written takes no memory.
        ids = self._tiles_of(footprint.lo_rc >> TILE_SHIFT, footprint.hi_rc >> TILE_SHIFT)
        r0, c0 = (footprint.lo_rc - (self._index_first << TILE_SHIFT)).astype(int)
        for c in np.unique(ids // CHUNK_TILES):
            raycast.apply_runs(footprint.miss_runs, footprint.hit_rc, self._index, r0, c0, TILE_SHIFT,
                               int(c) * CHUNK_TILES, *self._pool.chunk(int(c)), miss, cfg.hit_log_odds,
                               cfg.min_log_odds, cfg.max_log_odds)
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
        self._widen_counts(self.observations + other.observations)
        ids, firsts = other._live_tiles()
        for tile, first_rc in zip(ids, firsts):
            first = first_rc >> TILE_SHIFT
            mine = self._tiles_of(first, first)[0, 0]
            (log_odds, hits, misses), theirs = self._pool.cells(mine), other._pool.cells(tile)
            log_odds += theirs[0]
            np.clip(log_odds, self.config.min_log_odds, self.config.max_log_odds, out=log_odds)
            hits += theirs[1]
            misses += theirs[2]
        self.observations += other.observations
        self.rays_cast += other.rays_cast
        self.hits_inserted += other.hits_inserted

    # --- export -----------------------------------------------------------------------------
    def _observed_span(self) -> tuple[slice, slice] | None:
        """The global rows and columns that hold observed cells, tile by tile (None: no cell)."""
        lo, hi = np.full(2, np.iinfo(np.int64).max), np.full(2, np.iinfo(np.int64).min)
        for tile, first in zip(*self._live_tiles()):
            _, hits, misses = self._pool.cells(tile)
            seen = (hits != 0) | (misses != 0)
            rows, cols = np.flatnonzero(seen.any(axis=1)), np.flatnonzero(seen.any(axis=0))
            if rows.size:
                lo = np.minimum(lo, first + [rows[0], cols[0]])
                hi = np.maximum(hi, first + [rows[-1], cols[-1]])
        if lo[0] > hi[0]:
            return None
        return slice(int(lo[0]), int(hi[0]) + 1), slice(int(lo[1]), int(hi[1]) + 1)

    def _crop(self, border_cells: int) -> tuple[slice, slice]:
        """The global rows and columns of the observed cells plus `border_cells`."""
        span = self._observed_span()
        if span is None:
            raise MappingError("the grid has no observed cells: no scan reached it")
        rows, cols = span
        return (slice(rows.start - border_cells, rows.stop + border_cells),
                slice(cols.start - border_cells, cols.stop + border_cells))

    def _classify_tile(self, tile: int, src, share: float, data: np.ndarray, weak: np.ndarray) -> None:
        """The trinary classes of the cells `src` (slices) of `tile` into `data` (int8), and those
        occupied through the hit-share rule alone into `weak` (bool), both of src's shape."""
        cfg = self.config
        lo, hits, misses = (cells[src] for cells in self._pool.cells(tile))
        seen = (hits != 0) | (misses != 0)
        data[seen & (lo < _logit(cfg.free_probability))] = OccupancyGrid.FREE
        by_log_odds = seen & (lo > _logit(cfg.occupied_probability))
        data[by_log_odds] = OccupancyGrid.OCCUPIED
        if share < 1.0:
            total = hits.astype(np.int64) + misses
            by_share = (hits >= cfg.min_hits) & (hits >= share * total)
            data[by_share] = OccupancyGrid.OCCUPIED
            weak[...] = by_share & ~by_log_odds

    def _classes(self, rows: slice, cols: slice, share: float, release: bool
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Trinary classes (H, W) int8 of the global cells `rows`, `cols`, their hit counts and the
        cells among them occupied through the hit-share rule alone (H, W) bool, tile by tile, a
        row of tiles at a time; with `release`, each tile is dropped once its cells are out."""
        shape = (rows.stop - rows.start, cols.stop - cols.start)
        data = np.empty(shape, dtype=np.int8)  # filled a row of tiles at a time: no page before it is needed
        hit_counts, weak = np.zeros(shape, dtype=self._pool.count_dtype), np.zeros(shape, dtype=bool)
        ids, firsts = self._live_tiles()
        band_start = rows.start
        while band_start < rows.stop:
            band_stop = min(((band_start >> TILE_SHIFT) + 1) << TILE_SHIFT, rows.stop)
            data[band_start - rows.start:band_stop - rows.start] = OccupancyGrid.UNKNOWN
            for k in np.flatnonzero(firsts[:, 0] == (band_start >> TILE_SHIFT) << TILE_SHIFT):
                lo = np.maximum(firsts[k], [band_start, cols.start])
                hi = np.minimum(firsts[k] + TILE, [band_stop, cols.stop])
                if (hi <= lo).any():
                    continue
                src = (slice(lo[0] - firsts[k][0], hi[0] - firsts[k][0]), slice(lo[1] - firsts[k][1], hi[1] - firsts[k][1]))
                dst = (slice(lo[0] - rows.start, hi[0] - rows.start), slice(lo[1] - cols.start, hi[1] - cols.start))
                self._classify_tile(ids[k], src, share, data[dst], weak[dst])
                hit_counts[dst] = self._pool.cells(ids[k])[1][src]
                if release:
                    self._drop_tile(ids[k], firsts[k])
            band_start = band_stop
        return data, hit_counts, weak

    def _drop_tile(self, tile: int, first_rc: np.ndarray) -> None:
        """Give back `tile`, whose first cell is global `first_rc`."""
        self._pool.drop(tile)
        self._index[tuple((first_rc >> TILE_SHIFT) - self._index_first)] = -1

    def _origin_xy(self, rows: slice, cols: slice) -> tuple[float, float]:
        return (cols.start * self.resolution_m, rows.start * self.resolution_m)

    def to_occupancy_grid(self, border_cells: int = 10, min_hit_share: float | None = None) -> OccupancyGrid:
        """Trinary grid (-1 / 0 / 100) cropped to the observed cells plus `border_cells`.

        Occupied: log-odds above the occupied threshold, or hit at least `min_hits` times in at
        least `min_hit_share` of its observations (default: the config's; 1.0: log-odds only).
        """
        return self.export(border_cells, min_hit_share)[0]

    def export(self, border_cells: int = 10, min_hit_share: float | None = None, release: bool = False
               ) -> tuple[OccupancyGrid, np.ndarray, np.ndarray]:
        """`to_occupancy_grid`, `hit_counts` and `weak_cells` in one pass over the grid; with
        `release` (the grid's last use), its tiles are dropped as their cells go into the map."""
        share = self.config.min_hit_share if min_hit_share is None else min_hit_share
        rows, cols = self._crop(border_cells)
        data, hits, weak = self._classes(rows, cols, share, release)
        if release:
            self.release()
        grid = OccupancyGrid(data, self.resolution_m, self._origin_xy(rows, cols), self.frame)
        return grid, hits, weak

    def hit_counts(self, border_cells: int = 10) -> np.ndarray:
        """(H, W) uint16 (uint32 past 65535 observations) observations that hit each cell, on the
        crop of `to_occupancy_grid`."""
        rows, cols = self._crop(border_cells)
        return self.cells((rows.start, cols.start), (rows.stop - rows.start, cols.stop - cols.start))[1]

    def weak_cells(self, border_cells: int = 10, min_hit_share: float | None = None) -> np.ndarray:
        """(H, W) bool, on the crop of `to_occupancy_grid`: the cells occupied through the
        hit-share rule alone (the log-odds do not call them occupied)."""
        return self.export(border_cells, min_hit_share)[2]

    def release(self) -> None:
        """Drop the cells of a grid exported for the last time (its counters stay, for the summary)."""
        self._pool = TilePool(self._pool.count_dtype)
        self._index = np.full((0, 0), -1, dtype=np.int32)
