"""Compiled kernels of one grid observation: the beams' lines and the fused cell update.

`draw_beams` rasterises the segments from the sensor to each beam's end into a uint8 mask as
OpenCV's `polylines` does for 8-connected lines with fractional bits (the same pixels, checked
against it in the tests), without building one Python object per beam.
`mask_runs` reads the window mask back as row runs of missed cells and a list of hit cells, and
`apply_runs` updates each of those cells once: a hit wins over a miss, log-odds clamped, hit and
miss counts kept (a cell is observed where either count is not zero).
"""

from __future__ import annotations

import numpy as np
from numba import njit

MISS, HIT = 1, 2  # mask values: passed through, hit (a hit wins)


@njit(cache=True, nogil=True)
def window_cells(sensor_xy, ends, hit_cells, resolution_m):
    """The global cells (row, col) spanned by the sensor (2,), the beam ends (B, 2) and the hit
    cells (H, 2), grown by one: -> lo (2,), hi (2,) int64."""
    lo = np.empty(2, np.int64)
    hi = np.empty(2, np.int64)
    lo[0] = hi[0] = np.int64(np.floor(sensor_xy[1] / resolution_m))
    lo[1] = hi[1] = np.int64(np.floor(sensor_xy[0] / resolution_m))
    for b in range(ends.shape[0]):
        r, c = np.int64(np.floor(ends[b, 1] / resolution_m)), np.int64(np.floor(ends[b, 0] / resolution_m))
        lo[0], hi[0], lo[1], hi[1] = min(lo[0], r), max(hi[0], r), min(lo[1], c), max(hi[1], c)
    for k in range(hit_cells.shape[0]):
        r, c = hit_cells[k, 0], hit_cells[k, 1]
        lo[0], hi[0], lo[1], hi[1] = min(lo[0], r), max(hi[0], r), min(lo[1], c), max(hi[1], c)
    return lo - 1, hi + 1


@njit(cache=True, nogil=True)
def _px(x, y, origin_x, origin_y, resolution_m, scale):
    return np.int32(np.rint((x - origin_x) / resolution_m * scale)), np.int32(np.rint((y - origin_y) / resolution_m * scale))


@njit(cache=True, nogil=True)
def fan_pixels(sensor_xy, angles, directions, free, origin_xy, resolution_m, scale, max_gap_rad):
    """The free-space fan of one observation in window pixels (x, y, `scale` per pixel, from the
    pixel centre `origin_xy`): beams sorted by angle (B,), unit directions (B, 2), free ranges
    (B,). Each wedge between neighbouring beams at most `max_gap_rad` apart reaches the nearer
    of their ranges. -> polygon (2B, 2) int32 (at each beam the wedge before it, then its own),
    beam ends (B, 2) int32, sensor (2,) int32, whether any wedge is filled."""
    n = angles.shape[0]
    wedge = np.zeros(n)
    filled_any = False
    for i in range(n):
        gap = angles[i + 1] - angles[i] if i + 1 < n else (angles[0] + 2.0 * np.pi) - angles[i]
        if gap <= max_gap_rad:
            wedge[i] = min(free[i], free[(i + 1) % n])
            filled_any = True
    polygon = np.empty((2 * n, 2), np.int32)
    ends = np.empty((n, 2), np.int32)
    sx, sy = sensor_xy[0], sensor_xy[1]
    ox, oy = origin_xy[0], origin_xy[1]
    for i in range(n):
        dx, dy = directions[i, 0], directions[i, 1]
        before = wedge[i - 1] if i > 0 else wedge[n - 1]
        polygon[2 * i, 0], polygon[2 * i, 1] = _px(sx + dx * before, sy + dy * before, ox, oy, resolution_m, scale)
        polygon[2 * i + 1, 0], polygon[2 * i + 1, 1] = _px(sx + dx * wedge[i], sy + dy * wedge[i], ox, oy,
                                                           resolution_m, scale)
        ends[i, 0], ends[i, 1] = _px(sx + dx * free[i], sy + dy * free[i], ox, oy, resolution_m, scale)
    sensor = np.empty(2, np.int32)
    sensor[0], sensor[1] = _px(sx, sy, ox, oy, resolution_m, scale)
    return polygon, ends, sensor, filled_any and n > 1


@njit(cache=True, nogil=True)
def _put(mask, x, y, value):
    if 0 <= x < mask.shape[1] and 0 <= y < mask.shape[0]:
        mask[y, x] = value


@njit(cache=True, nogil=True)
def _line(mask, x1, y1, x2, y2, value):
    """One 8-connected segment between integer pixels (x, y), both ends included, walked left to
    right along x with the error term and tie rule of OpenCV's line iterator."""
    if x2 < x1:
        x1, x2, y1, y2 = x2, x1, y2, y1
    dx, dy = x2 - x1, y2 - y1
    sy = 1 if dy >= 0 else -1
    dy = abs(dy)
    steep = dy > dx
    major, minor = (dy, dx) if steep else (dx, dy)
    err = major - 2 * minor
    h, w = mask.shape
    if x1 >= 0 and x2 < w and min(y1, y2) >= 0 and max(y1, y2) < h:
        # Inside the mask (the usual case): no bounds test per pixel, and the minor step taken
        # by arithmetic rather than a branch (its outcome alternates unpredictably).
        flat = mask.reshape(-1)
        at = y1 * w + x1
        major_step, minor_step = (sy * w, 1) if steep else (1, sy * w)
        for _ in range(major + 1):
            flat[at] = value
            step = 1 if err < 0 else 0
            err += 2 * major * step - 2 * minor
            at += major_step + minor_step * step
        return
    x, y = x1, y1
    for _ in range(major + 1):
        _put(mask, x, y, value)
        step_minor = err < 0
        err += -2 * minor + (2 * major if step_minor else 0)
        if steep:
            y += sy
            if step_minor:
                x += 1
        else:
            x += 1
            if step_minor:
                y += sy


@njit(cache=True, nogil=True)
def draw_beams(mask, origin_px, ends_px, shift, value):
    """Segments from `origin_px` (2,) to each of `ends_px` (B, 2), integer pixel (x, y) with
    `shift` fractional bits (rounded half up to whole pixels first, as OpenCV does for
    8-connected lines), drawn into `mask` (H, W) uint8 as `value`."""
    half = (1 << shift) >> 1
    x0, y0 = (np.int64(origin_px[0]) + half) >> shift, (np.int64(origin_px[1]) + half) >> shift
    for b in range(ends_px.shape[0]):
        _line(mask, x0, y0, (np.int64(ends_px[b, 0]) + half) >> shift, (np.int64(ends_px[b, 1]) + half) >> shift,
              value)


@njit(cache=True, nogil=True)
def mark_hits(mask, hit_rc):
    """Cells `hit_rc` (H, 2) window (row, col) become HIT in `mask`."""
    for k in range(hit_rc.shape[0]):
        mask[hit_rc[k, 0], hit_rc[k, 1]] = HIT


@njit(cache=True, nogil=True)
def mask_runs(mask, width, max_hits):
    """The marked cells of `mask` (h, W) uint8, its first `width` columns (W a multiple of 8, the
    rest zero), at most `max_hits` of them HIT: -> runs (R, 3) int32 (row, first col, end col) of
    consecutive MISS cells, and the HIT cells (K, 2) int32 (row, col). Eight cells at a time where
    they are all blank or all MISS (most of a fan), one at a time elsewhere."""
    h, w = mask.shape
    words = mask.reshape(-1).view(np.uint64)
    zero, all_miss = np.uint64(0), np.uint64(0x0101010101010101 * MISS)  # all_miss: the same either endianness
    per_row = w // 8
    # sized for the worst case (arrays that grow inside the loop would slow all of it down)
    runs = np.empty((h * ((width + 1) // 2), 3), np.int32)
    hit_rc = np.empty((max_hits, 2), np.int32)
    n_runs = n_hits = 0
    for i in range(h):
        start = -1
        for k in range(per_row):
            word = words[i * per_row + k]
            if word == zero:
                if start >= 0:
                    runs[n_runs, 0], runs[n_runs, 1], runs[n_runs, 2] = i, start, 8 * k
                    n_runs += 1
                    start = -1
                continue
            if word == all_miss and 8 * k + 8 <= width:
                if start < 0:
                    start = 8 * k
                continue
            for j in range(8 * k, min(8 * k + 8, width)):
                v = mask[i, j]
                if v == MISS:
                    if start < 0:
                        start = j
                    continue
                if start >= 0:
                    runs[n_runs, 0], runs[n_runs, 1], runs[n_runs, 2] = i, start, j
                    n_runs += 1
                    start = -1
                if v == HIT:
                    hit_rc[n_hits, 0], hit_rc[n_hits, 1] = i, j
                    n_hits += 1
        if start >= 0:
            runs[n_runs, 0], runs[n_runs, 1], runs[n_runs, 2] = i, start, width
            n_runs += 1
    return runs[:n_runs].copy(), hit_rc[:n_hits].copy()


@njit(cache=True, nogil=True)
def apply_runs(runs, hit_rc, index, r0, c0, shift, first_tile, log_odds, hits, misses, miss_step, hit_step,
               lo_clamp, hi_clamp):
    """`apply_observation` of the cells `mask_runs` gives (window cells offset by r0, c0 from the
    first cell of the first tile of `index`) in a tiled grid: `index` (TR, TC) int32 holds the id
    of each tile (2**shift cells a side), `log_odds`, `hits` and `misses` (n * side, side) the
    cells of tiles first_tile .. first_tile + n - 1, a tile's rows after another's (the other
    tiles' cells are left to their own call). Each cell of a run updated once as a miss, each hit
    cell once as a hit."""
    miss32, hit32 = np.float32(miss_step), np.float32(hit_step)
    lo32, hi32 = np.float32(lo_clamp), np.float32(hi_clamp)
    low = (1 << shift) - 1
    n = log_odds.shape[0] >> shift
    for k in range(runs.shape[0]):
        r = r0 + runs[k, 0]
        a, b = c0 + runs[k, 1], c0 + runs[k, 2]
        row, tiles = r & low, index[r >> shift]
        while a < b:  # the run's part in each tile it crosses
            end = min(b, (a | low) + 1)
            t = tiles[a >> shift] - first_tile
            if 0 <= t < n:
                at, j0, m = (t << shift) + row, a & low, end - a
                # one array per loop: each vectorises
                lo_row = log_odds[at, j0:j0 + m]
                for j in range(m):
                    lo_row[j] = min(max(lo_row[j] + miss32, lo32), hi32)
                miss_row = misses[at, j0:j0 + m]
                for j in range(m):
                    miss_row[j] += 1
            a = end
    for k in range(hit_rc.shape[0]):
        r, c = r0 + hit_rc[k, 0], c0 + hit_rc[k, 1]
        t = index[r >> shift, c >> shift] - first_tile
        if 0 <= t < n:
            at, j = (t << shift) + (r & low), c & low
            log_odds[at, j] = min(max(log_odds[at, j] + hit32, lo32), hi32)
            hits[at, j] += 1
