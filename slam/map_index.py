"""The local map's search index: a compiled spatial hash that grows with each scan and keeps its normals.

Cells are cubes of `cell_m`. An open-addressing table (numpy arrays, numba loops) maps each cell's
key to its row in dense per-cell arrays. A cell fills as a KISS-ICP voxel does (at most `capacity`
points, none closer than KISS-ICP's map resolution, first come), so the index holds what KISS-ICP's
map holds; of those, the first point in each octant (a sub-voxel of cell_m / 2) is searchable, and
its slot is `row * 8 + octant`. Normals are computed when a point is first matched and cached with
the reach of their neighbourhood; a point added closer than that reach makes the normal stale (it
would now be among the neighbours), so a cached normal equals the one computed afresh (or, with a
refresh share, once a share of its neighbours has arrived: MapIndex).
Nothing is rebuilt per scan: the rows only grow, and are pruned to the robot's surroundings now and
then. The rows are dense so that neither costs a scan much: they are allocated for 2^17 cells at the
start (pages never written cost nothing), growing beyond copies them in one block and rehashes only
the keys (12 bytes a slot against ~650 a row), and pruning moves only as many rows as go.
Also here, on the same hash: the voxel subsample of a scan and the floor of its columns.
"""

from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

_OFFSET = 1 << 20  # cell coordinates in [-2^20, 2^20): +-100 km at 0.1 m cells
_EMPTY = np.int64(-1)
# Occupancy bits: one 64-bit word per (x, y) cell column, a bit per z cell, both taken modulo the
# grid (512 x 512 columns x 64 bits, 2 MB). A clear bit proves a cell holds no searchable point (a
# set one may be another cell's alias), so a search skips empty columns and cells without a look-up.
_GRID_BITS = 9
# How far beyond a registration point's first match its clearance search looks (Clearance): farther
# than its later iterations move it (millimetres), close enough to cost the first search little.
CLEARANCE_M = 0.05
# With a line ratio (MapIndex), a line within acos(LINE_MAX_UZ) = 60 degrees of the vertical keeps
# its smallest axis as its normal (a trunk, a post): see _surface_normal.
LINE_MAX_UZ = 0.5


@njit(cache=True, inline="always")
def _pack(ix, iy, iz):
    return ((ix + _OFFSET) << 42) | ((iy + _OFFSET) << 21) | (iz + _OFFSET)


@njit(cache=True, inline="always")
def _home(keys, key):
    """The slot where the probe for `key` starts."""
    h = key ^ (key >> 29)  # mix the high (x, y) bits into the low ones the mask keeps
    h = h * np.int64(-4658895280553007687)
    return (h ^ (h >> 32)) & (len(keys) - 1)


@njit(cache=True, inline="always")
def _slot(keys, key):
    mask = len(keys) - 1
    i = _home(keys, key)
    while keys[i] != _EMPTY and keys[i] != key:
        i = (i + 1) & mask
    return i


@njit(cache=True, inline="always")
def _cell_of(x, y, z, cell_m):
    return np.int64(np.floor(x / cell_m)), np.int64(np.floor(y / cell_m)), np.int64(np.floor(z / cell_m))


@intrinsic
def _prefetch(typingctx, array, index):
    """Ask the CPU to fetch the cache line of array[index] (1-D) ahead of its use."""
    def codegen(context, builder, signature, args):
        ary = context.make_array(signature.args[0])(context, builder, args[0])
        ptr = cgutils.get_item_pointer(context, builder, signature.args[0], ary, [args[1]])
        fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [
            ir.IntType(8).as_pointer(), ir.IntType(32), ir.IntType(32), ir.IntType(32)]), "llvm.prefetch.p0i8")
        builder.call(fn, [builder.bitcast(ptr, ir.IntType(8).as_pointer()), ir.Constant(ir.IntType(32), 0),
                          ir.Constant(ir.IntType(32), 3), ir.Constant(ir.IntType(32), 1)])
        return context.get_dummy_value()
    return types.void(array, types.intp), codegen


@njit(cache=True, inline="always")
def _rows_around(keys, rows, bits, cx, cy, cz, found_rows):
    """Into found_rows (27,): the rows of the cells within one cell of (cx, cy, cz) that hold a
    searchable point; returns their count. Two passes (the slots, prefetched, then the look-ups), so
    that the table's cache misses of different cells overlap instead of following one another;
    cells whose occupancy bit is clear are skipped without a look-up."""
    span = _z_bits(cz - 1, cz + 1)
    n = 0
    for dx in range(-1, 2):
        for dy in range(-1, 2):
            column = bits[_column(cx + dx, cy + dy)]
            if column & span == 0:
                continue
            for dz in range(-1, 2):
                if column & _z_bit(cz + dz) != 0:
                    found_rows[n] = _pack(cx + dx, cy + dy, cz + dz)
                    _prefetch(keys, _home(keys, found_rows[n]))  # the slot's key and row share a line
                    n += 1
    cells = 0
    for c in range(n):
        i = _slot(keys, found_rows[c])
        if keys[i] != _EMPTY:
            found_rows[cells] = rows[i]
            cells += 1
    return cells


@njit(cache=True, inline="always")
def _prefetch_rows(data, found_rows, cells):
    """Prefetch the (8, 3) float64 rows (192 bytes, three lines) found_rows[:cells] of `data` (flat)."""
    for c in range(cells):
        for line in range(0, 24, 8):
            _prefetch(data, found_rows[c] * 24 + line)


# --- voxel subsample ------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _first_per_voxel(points, voxel_m):
    n = len(points)
    size = 1
    while size < 2 * n + 16:
        size *= 2
    keys = np.full(size, _EMPTY, dtype=np.int64)
    keep = np.empty(n, dtype=np.int64)
    kept = 0
    for j in range(n):
        ix, iy, iz = _cell_of(points[j, 0], points[j, 1], points[j, 2], voxel_m)
        key = _pack(ix, iy, iz)
        i = _slot(keys, key)
        if keys[i] == _EMPTY:
            keys[i] = key
            keep[kept] = j
            kept += 1
    return keep[:kept]


def voxel_subsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """(N, 3) -> ascending indices of the first point in each occupied voxel of `voxel_m` (KISS-ICP's rule)."""
    return _first_per_voxel(np.ascontiguousarray(points, dtype=np.float64), float(voxel_m))


@njit(cache=True, nogil=True)
def _in_range(points, stamps, min2, max2):
    out = np.empty((len(points), 3))
    out_stamps = np.empty(len(points), dtype=np.int64)
    kept = 0
    for j in range(len(points)):
        x, y, z = points[j, 0], points[j, 1], points[j, 2]
        r2 = x * x + y * y + z * z
        if np.isfinite(r2) and min2 <= r2 <= max2:
            out[kept, 0], out[kept, 1], out[kept, 2] = x, y, z
            out_stamps[kept] = stamps[j]
            kept += 1
    return out[:kept], out_stamps[:kept]


def in_range(points: np.ndarray, stamps: np.ndarray, min_m: float, max_m: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) points and their (N,) int64 stamps -> those of the finite points whose range lies in
    [min_m, max_m], in their order (float64 copies; one pass instead of a mask and two gathers)."""
    return _in_range(np.ascontiguousarray(points, dtype=np.float64), np.ascontiguousarray(stamps, dtype=np.int64),
                     float(min_m) ** 2, float(max_m) ** 2)


@njit(cache=True, nogil=True)
def _column_floor(points, cell_m, cx, cy, radius_m):
    n = len(points)
    size = 1
    while size < 2 * n + 16:
        size *= 2
    keys = np.full(size, _EMPTY, dtype=np.int64)
    lowest = np.full(size, np.inf)
    slot = np.full(n, -1, dtype=np.int64)
    r2 = radius_m * radius_m
    for j in range(n):
        if (points[j, 0] - cx) ** 2 + (points[j, 1] - cy) ** 2 >= r2:
            continue
        ix, iy, _ = _cell_of(points[j, 0], points[j, 1], 0.0, cell_m)
        key = _pack(ix, iy, 0)
        i = _slot(keys, key)
        keys[i] = key
        lowest[i] = min(lowest[i], points[j, 2])
        slot[j] = i
    out = np.full(n, np.inf)
    for j in range(n):
        if slot[j] >= 0:
            out[j] = lowest[slot[j]]
    return out


def column_floor(points: np.ndarray, cell_m: float, centre_xy=(0.0, 0.0), radius_m: float = np.inf) -> np.ndarray:
    """(N, 3) -> (N,) the lowest z in each point's (x, y) column of `cell_m` among the points
    within `radius_m` of `centre_xy` (horizontally); inf for the points beyond it."""
    return _column_floor(np.ascontiguousarray(points, dtype=np.float64), float(cell_m), float(centre_xy[0]),
                         float(centre_xy[1]), float(radius_m))


_SLOT_AHEAD, _ROW_AHEAD = 16, 8  # points: how far ahead _add and _publish ask for a cell's slot, then its row


@njit(cache=True, inline="always")
def _prefetch_slot(keys, points, a, cell_m):
    """Prefetch the table slot where the look-up of points[a]'s cell starts (none beyond the points)."""
    if a < len(points):
        cx, cy, cz = _cell_of(points[a, 0], points[a, 1], points[a, 2], cell_m)
        _prefetch(keys, _home(keys, _pack(cx, cy, cz)))


@njit(cache=True, inline="always")
def _row_ahead(keys, rows, points, b, cell_m):
    """The row of points[b]'s cell, looked up ahead of its use (its slot prefetched earlier); -1
    where the cell is not in the table (yet) or b lies beyond the points."""
    if b >= len(points):
        return -1
    cx, cy, cz = _cell_of(points[b, 0], points[b, 1], points[b, 2], cell_m)
    s = _slot(keys, _pack(cx, cy, cz))
    return rows[s] if keys[s] != _EMPTY else -1


# --- the index's table ----------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _add(keys, rows, row_keys, vox, pts, nrm, reach, left, used, points, cell_m, min_spacing_m, taken):
    """KISS-ICP's rule: a cell takes a point while it holds fewer than its capacity and none closer
    than min_spacing_m. Marks `taken`; returns (cells in use, points done): fewer than all when the
    table (kept under half load) or the rows must grow first. A new cell's row is emptied here, so
    that rows beyond those in use need no filling. Each point's table slot and row are asked for
    ahead (_SLOT_AHEAD, _ROW_AHEAD): a sweep's points in order lie all over the map, and their
    look-ups' cache misses now overlap."""
    capacity = vox.shape[1]
    row_len = capacity * 3
    flat = vox.reshape(len(vox) * row_len)
    spacing2 = min_spacing_m * min_spacing_m
    previous, i = _EMPTY, 0  # the last point's cell and slot: a sweep's neighbours in order often share a cell
    for j in range(len(points)):
        _prefetch_slot(keys, points, j + _SLOT_AHEAD, cell_m)
        ahead = _row_ahead(keys, rows, points, j + _ROW_AHEAD, cell_m)
        if ahead >= 0:  # the row's first point and its last, which says whether the cell is full
            _prefetch(flat, ahead * row_len)
            _prefetch(flat, ahead * row_len + row_len - 3)
        x, y, z = points[j, 0], points[j, 1], points[j, 2]
        cx, cy, cz = _cell_of(x, y, z, cell_m)
        key = _pack(cx, cy, cz)
        if key != previous:  # a slot stays its key's while the table does not grow (a new call)
            i = _slot(keys, key)
            previous = key
        if keys[i] == _EMPTY:
            if 2 * (used + 1) > len(keys) or used == len(vox):
                return used, j
            keys[i], rows[i], row_keys[used] = key, used, key
            vox[used], pts[used], nrm[used], reach[used] = np.nan, np.nan, np.nan, 0.0
            used += 1
        r = rows[i]
        if not np.isnan(vox[r, capacity - 1, 0]):  # full (a cell fills in order): most cells of a known place
            continue
        n = 0
        crowded = False
        while n < capacity and not np.isnan(vox[r, n, 0]):
            if (vox[r, n, 0] - x) ** 2 + (vox[r, n, 1] - y) ** 2 + (vox[r, n, 2] - z) ** 2 < spacing2:
                crowded = True
                break
            n += 1
        if not crowded and n < capacity:
            vox[r, n, 0], vox[r, n, 1], vox[r, n, 2] = x, y, z
            taken[j] = True
    return used, len(points)


@njit(cache=True, inline="always")
def _column(ix, iy):
    mask = (1 << _GRID_BITS) - 1
    return ((ix & mask) << _GRID_BITS) | (iy & mask)


@njit(cache=True, inline="always")
def _z_bit(iz):
    return np.uint64(1) << np.uint64(iz & 63)


@njit(cache=True, inline="always")
def _z_bits(z0, z1):
    """The bits of the z cells z0..z1 (a span below 64 wraps around the word)."""
    if z1 - z0 >= 63:
        return ~np.uint64(0)
    run = (np.uint64(1) << np.uint64(z1 - z0 + 1)) - np.uint64(1)
    s = np.uint64(z0 & 63)
    if s == 0:
        return run
    return (run << s) | (run >> (np.uint64(64) - s))


@njit(cache=True, nogil=True)
def _occupancy(row_keys, pts, used, bits):
    """Set `bits` to the occupancy bits of the first `used` rows' searchable points."""
    bits[:] = 0
    for r in range(used):
        for o in range(8):
            if not np.isnan(pts[r, o, 0]):
                ix, iy, iz = _coords(row_keys[r])
                bits[_column(ix, iy)] |= _z_bit(iz)
                break
    return bits


@njit(cache=True, nogil=True)
def _publish(keys, rows, bits, pts, nrm, reach, left, points, cell_m, stale):
    """Make points searchable where their octant is empty (cells pruned meanwhile are skipped), set
    their occupancy bits, and (with `stale`) count them into the cached normals whose
    neighbourhood they enter, staling those that have taken as many as they absorb (`left`,
    set by _normal_of). Returns how many became searchable. Slots and rows asked for ahead, as in _add."""
    half = 0.5 * cell_m
    added = 0
    found_rows = np.empty(27, dtype=np.int64)
    normals = nrm.reshape(len(nrm) * 24)
    coords = pts.reshape(len(pts) * 24)
    for j in range(len(points)):
        _prefetch_slot(keys, points, j + _SLOT_AHEAD, cell_m)
        ahead = _row_ahead(keys, rows, points, j + _ROW_AHEAD, cell_m)
        if ahead >= 0:  # the cell's (8, 3) searchable points: three lines
            for line in range(0, 24, 8):
                _prefetch(coords, ahead * 24 + line)
        x, y, z = points[j, 0], points[j, 1], points[j, 2]
        cx, cy, cz = _cell_of(x, y, z, cell_m)
        i = _slot(keys, _pack(cx, cy, cz))
        if keys[i] == _EMPTY:
            continue
        i = rows[i]
        o = (int(x - cx * cell_m >= half) << 2) | (int(y - cy * cell_m >= half) << 1) | int(z - cz * cell_m >= half)
        if not np.isnan(pts[i, o, 0]):
            continue
        pts[i, o, 0], pts[i, o, 1], pts[i, o, 2] = x, y, z
        bits[_column(cx, cy)] |= _z_bit(cz)
        added += 1
        if not stale:
            continue
        # a cached normal belongs to a searchable point: its cell's bit is set
        cells = _rows_around(keys, rows, bits, cx, cy, cz, found_rows)
        _prefetch_rows(normals, found_rows, cells)
        for c in range(cells):
            k = found_rows[c]
            for o in range(8):
                if not np.isnan(nrm[k, o, 0]) and (
                        (pts[k, o, 0] - x) ** 2 + (pts[k, o, 1] - y) ** 2 + (pts[k, o, 2] - z) ** 2 < reach[k, o]):
                    left[k, o] -= 1
                    if left[k, o] <= 0:
                        nrm[k, o, 0] = np.nan
    return added


@njit(cache=True, inline="always")
def _coords(key):
    mask21 = (np.int64(1) << 21) - 1
    return ((key >> 42) & mask21) - _OFFSET, ((key >> 21) & mask21) - _OFFSET, (key & mask21) - _OFFSET


@njit(cache=True, inline="always")
def _outside(key, centre, radius_m, cell_m):
    """Whether the centre of the cell `key` lies beyond `radius_m` of `centre`."""
    ix, iy, iz = _coords(key)
    return ((ix + 0.5) * cell_m - centre[0]) ** 2 + ((iy + 0.5) * cell_m - centre[1]) ** 2 + (
        (iz + 0.5) * cell_m - centre[2]) ** 2 > radius_m * radius_m


def _new_table(slots: int) -> tuple[np.ndarray, np.ndarray]:
    """(keys, rows) of `slots` empty slots, interleaved in one (slots, 2) block: a look-up reads a
    slot's key and row from one cache line (the table is megabytes, and most look-ups miss)."""
    table = np.empty((slots, 2), np.int64)
    table[:, 0], table[:, 1] = _EMPTY, 0
    return table[:, 0], table[:, 1]


@njit(cache=True, nogil=True)
def _key_table(keys, rows, new_row, new_keys, new_rows):
    """Into the empty table (new_keys, new_rows): the keys of (keys, rows), taken in their slot
    order, each now at row new_row[row] (-1: dropped)."""
    for i in range(len(keys)):
        if keys[i] == _EMPTY or new_row[rows[i]] < 0:
            continue
        k = _slot(new_keys, keys[i])
        new_keys[k], new_rows[k] = keys[i], new_row[rows[i]]


@njit(cache=True, nogil=True)
def _fill_holes(keep, row_keys, vox, pts, nrm, reach, left):
    """Move the last kept rows into the dropped rows below the count kept, so that the kept rows
    come first and only as many rows move as go (row order changes no search: their results
    follow the cells' positions, not their rows). Returns each row's new row (-1: dropped), the
    count kept and how many searchable points went."""
    kept, gone = 0, 0
    for r in range(len(keep)):
        if keep[r]:
            kept += 1
            continue
        for o in range(8):
            gone += not np.isnan(pts[r, o, 0])
    new_row = np.full(len(keep), -1, dtype=np.int64)
    tail = len(keep)
    for r in range(kept):
        if keep[r]:
            new_row[r] = r
            continue
        tail -= 1
        while not keep[tail]:  # there is a kept row at or above `kept` for each hole below it
            tail -= 1
        row_keys[r], vox[r], pts[r], nrm[r], reach[r] = row_keys[tail], vox[tail], pts[tail], nrm[tail], reach[tail]
        left[r] = left[tail]
        new_row[tail] = r
    return new_row, kept, gone


@njit(cache=True, nogil=True)
def _inside(row_keys, centre, radius_m, cell_m):
    """(R,) whether each row's cell centre lies within `radius_m` of `centre`."""
    keep = np.empty(len(row_keys), dtype=np.bool_)
    for r in range(len(row_keys)):
        keep[r] = not _outside(row_keys[r], centre, radius_m, cell_m)
    return keep


@njit(cache=True, nogil=True)
def _voxel_points_near(keys, rows, vox, used, cx, cy, radius_m):
    """The points the `used` cells hold (in slot order, each cell's in order) that lie within
    `radius_m` of (cx, cy) horizontally: one pass over the table, no copy of the cells beyond. In
    slot order the rows come from all over memory: they are listed first and each is prefetched
    16 cells ahead, so that their cache misses overlap (39k cells: 3.5 -> 1.5 ms)."""
    order = np.empty(used, dtype=np.int64)
    m = 0
    for i in range(len(keys)):
        if keys[i] != _EMPTY:
            order[m] = rows[i]
            m += 1
    flat, row_size = vox.reshape(-1), vox.shape[1] * 3
    out = np.empty((used * vox.shape[1], 3))  # pages left unwritten cost nothing
    r2 = radius_m * radius_m
    n = 0
    for k in range(m):
        if k + 16 < m:
            for line in range(0, row_size, 8):
                _prefetch(flat, order[k + 16] * row_size + line)
        r = order[k]
        for c in range(vox.shape[1]):
            x, y = vox[r, c, 0], vox[r, c, 1]
            if not np.isnan(x) and (x - cx) ** 2 + (y - cy) ** 2 < r2:
                out[n, 0], out[n, 1], out[n, 2] = x, y, vox[r, c, 2]
                n += 1
    return out[:n]


# --- searches -------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _gap(d, f):
    """Distance, in cells, from a point at fraction f in [0, 1) of its cell to the cell d steps away."""
    if d < 0:
        return f - d - 1.0
    return max(0.0, d - f)


@njit(cache=True, inline="always")
def _nearest_one(keys, rows, bits, pts, flat, cell_m, rings, x, y, z, max_dist_m, h, two):
    """(squared distance, flat slot) of the searchable point nearest (x, y, z) within max_dist_m, or
    (max_dist_m^2, -1); h : a likely match's slot (outside [0, len(flat)): none). With `two`, also
    a squared distance within which no other point lies: the second nearest's, but the search looks
    only CLEARANCE_M beyond the nearest (max_dist_m^2 where it finds none there)."""
    cx, cy, cz = _cell_of(x, y, z, cell_m)
    fx, fy, fz = x / cell_m - cx, y / cell_m - cy, z / cell_m - cz
    best, best_j = max_dist_m * max_dist_m, -1
    second = best
    if 0 <= h < len(flat) and not np.isnan(flat[h, 0]):  # a previous match bounds the search from the start
        d2 = (flat[h, 0] - x) ** 2 + (flat[h, 1] - y) ** 2 + (flat[h, 2] - z) ** 2
        if d2 < best:
            best, best_j = d2, h
    bound = _bound(best, second, two)
    for ring in range(2):  # the own cell first: a close match prunes the others
        span = _z_bits(cz - rings * ring, cz + rings * ring)
        for dx in range(-rings * ring, rings * ring + 1):
            gx = _gap(dx, fx) * cell_m
            if gx * gx >= bound:
                continue
            for dy in range(-rings * ring, rings * ring + 1):
                gy = _gap(dy, fy) * cell_m
                if gx * gx + gy * gy >= bound:
                    continue
                column = bits[_column(cx + dx, cy + dy)]
                if column & span == 0:
                    continue
                for dz in range(-rings * ring, rings * ring + 1):
                    gz = _gap(dz, fz) * cell_m
                    if gx * gx + gy * gy + gz * gz >= bound or (ring == 1 and dx == 0 and dy == 0 and dz == 0):
                        continue
                    if column & _z_bit(cz + dz) == 0:
                        continue
                    i = _slot(keys, _pack(cx + dx, cy + dy, cz + dz))
                    if keys[i] == _EMPTY:
                        continue
                    i = rows[i]
                    for o in range(8):
                        if np.isnan(pts[i, o, 0]):
                            continue
                        d2 = (pts[i, o, 0] - x) ** 2 + (pts[i, o, 1] - y) ** 2 + (pts[i, o, 2] - z) ** 2
                        if d2 < best:
                            second = best
                            best, best_j = d2, i * 8 + o
                        elif d2 < second and i * 8 + o != best_j:  # the hint, met again
                            second = d2
                        bound = _bound(best, second, two)
    return best, best_j, min(second, bound)


@njit(cache=True, inline="always")
def _bound(best, second, two):
    """The squared distance beyond which a search skips cells: the nearest's, or with `two` the
    second nearest's, at most CLEARANCE_M beyond the nearest."""
    if not two:
        return best
    return min(second, (np.sqrt(best) + CLEARANCE_M) ** 2)


@njit(cache=True, nogil=True)
def _nearest(keys, rows, bits, pts, cell_m, queries, max_dist_m, hint):
    m = len(queries)
    none = len(pts) * 8
    flat = pts.reshape(none, 3)
    dist = np.full(m, np.inf)
    idx = np.full(m, none, dtype=np.int64)
    rings = max(1, int(np.ceil(max_dist_m / cell_m)))
    for q in range(m):
        best, best_j, _ = _nearest_one(keys, rows, bits, pts, flat, cell_m, rings, queries[q, 0], queries[q, 1],
                                       queries[q, 2], max_dist_m, hint[q], False)
        if best_j >= 0:
            dist[q] = np.sqrt(best)
            idx[q] = best_j
    return dist, idx


@njit(cache=True, nogil=True)
def _k_nearest(keys, rows, bits, pts, cell_m, x, y, z, k, best_d, best_j, found_rows):
    """Fill best_d/best_j (k,) with the k nearest stored points within one ring of cells of (x, y, z),
    ascending; returns how many were found. The cells' rows first, then their points, prefetched
    (found_rows (27,): room for the rows)."""
    flat = pts.reshape(len(pts) * 8, 3)
    cx, cy, cz = _cell_of(x, y, z, cell_m)
    cells = _rows_around(keys, rows, bits, cx, cy, cz, found_rows)
    _prefetch_rows(pts.reshape(len(pts) * 24), found_rows, cells)
    found = 0
    for c in range(cells):
        for o in range(8):
            j = found_rows[c] * 8 + o
            if np.isnan(flat[j, 0]):
                continue
            d2 = (flat[j, 0] - x) ** 2 + (flat[j, 1] - y) ** 2 + (flat[j, 2] - z) ** 2
            if found < k:
                pos = found
                found += 1
            elif d2 < best_d[k - 1]:
                pos = k - 1
            else:
                continue
            while pos > 0 and best_d[pos - 1] > d2:  # insertion into the sorted short list
                best_d[pos] = best_d[pos - 1]
                best_j[pos] = best_j[pos - 1]
                pos -= 1
            best_d[pos] = d2
            best_j[pos] = j
    return found


@njit(cache=True, inline="always")
def _normal_of(keys, rows, bits, pts, flat, cache, cache_reach, cache_left, cell_m, w, k, absorb, best_d, best_j,
               found_rows, cov, line_ratio):
    """Where flat slot w has no cached normal: compute it from its k nearest and cache it with the
    squared distance of their farthest (any distance while fewer than k) and the count of points
    arriving within it that it absorbs before it is stale (`absorb`; one while fewer than k: each
    weighs much). Sums in scalars (no per-point arrays), each in the order of a sum over the neighbours."""
    if not np.isnan(cache[w, 0]):
        return
    found = _k_nearest(keys, rows, bits, pts, cell_m, flat[w, 0], flat[w, 1], flat[w, 2], k, best_d, best_j, found_rows)
    mx = my = mz = 0.0
    for c in range(found):
        j = best_j[c]
        mx += flat[j, 0]
        my += flat[j, 1]
        mz += flat[j, 2]
    mx, my, mz = mx / found, my / found, mz / found
    sxx = sxy = sxz = syy = syz = szz = 0.0
    for c in range(found):
        j = best_j[c]
        dx, dy, dz = flat[j, 0] - mx, flat[j, 1] - my, flat[j, 2] - mz
        sxx += dx * dx
        sxy += dx * dy
        sxz += dx * dz
        syy += dy * dy
        syz += dy * dz
        szz += dz * dz
    cov[0, 0], cov[0, 1], cov[0, 2] = sxx, sxy, sxz
    cov[1, 0], cov[1, 1], cov[1, 2] = sxy, syy, syz
    cov[2, 0], cov[2, 1], cov[2, 2] = sxz, syz, szz
    _surface_normal(cov, cache[w], line_ratio)
    cache_reach[w] = best_d[k - 1] if found == k else np.inf
    cache_left[w] = absorb if found == k else 1


@njit(cache=True, nogil=True)
def _normals(keys, rows, bits, pts, nrm, reach, left, cell_m, which, k, absorb, line_ratio):
    """(K, 3) normals of the stored points `which` (flat slots), computed where stale."""
    flat = pts.reshape(len(pts) * 8, 3)
    cache = nrm.reshape(len(pts) * 8, 3)
    cache_reach = reach.reshape(len(pts) * 8)
    cache_left = left.reshape(len(pts) * 8)
    out = np.empty((len(which), 3))
    best_d = np.empty(k)
    best_j = np.empty(k, dtype=np.int64)
    found_rows = np.empty(27, dtype=np.int64)
    cov = np.empty((3, 3))
    for q in range(len(which)):
        _normal_of(keys, rows, bits, pts, flat, cache, cache_reach, cache_left, cell_m, which[q], k, absorb, best_d,
                   best_j, found_rows, cov, line_ratio)
        out[q] = cache[which[q]]
    return out


_AHEAD = 2  # queries: how far ahead _plane_system asks for the memory a query will read


@njit(cache=True, inline="always")
def _prefetch_query(keys, coords, normals, body, R, t, cell_m, q, mode, first, none):
    """Prefetch what query q of _plane_system reads first: its kept match's point and normal, or
    the table slot of its own cell."""
    if q >= len(body):
        return
    if mode == 2 and first[q] < none:
        _prefetch(coords, first[q] * 3)
        _prefetch(normals, first[q] * 3)
        return
    px, py, pz = body[q, 0], body[q, 1], body[q, 2]
    cx, cy, cz = _cell_of(R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + t[0], R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + t[1],
                          R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + t[2], cell_m)
    _prefetch(keys, _home(keys, _pack(cx, cy, cz)))


@njit(cache=True, nogil=True)
def _plane_system(keys, rows, bits, pts, nrm, reach, left, cell_m, body, R, t, max_dist_m, sigma, k, absorb, hint,
                  mode, anchor, clear, first, line_ratio):
    """The point-to-plane Gauss-Newton system of `body` (N, 3) at (R, t) in one pass: per point the
    nearest searchable point within max_dist_m, its normal n, the residual r = n.(R p + t - q), the
    Jacobian J = (p x R^T n, R^T n) and the weight sigma^2 / (sigma + r^2)^2 (KISS-ICP's
    Geman-McClure); returns H (6, 6), g (6,), the count and the matches (N,) (`none` where none).
    mode 1 fills the clearance (anchor, clear, first: `Clearance`), mode 2 uses it and renews it where
    it searches, 0 neither."""
    none = len(pts) * 8
    flat = pts.reshape(none, 3)
    cache = nrm.reshape(none, 3)
    cache_reach = reach.reshape(none)
    cache_left = left.reshape(none)
    rings = max(1, int(np.ceil(max_dist_m / cell_m)))
    H = np.zeros((6, 6))
    g = np.zeros(6)
    J = np.empty(6)
    match = np.full(len(body), none, dtype=np.int64)
    best_d = np.empty(k)
    best_j = np.empty(k, dtype=np.int64)
    found_rows = np.empty(27, dtype=np.int64)
    cov = np.empty((3, 3))
    coords, normals = pts.reshape(none * 3), nrm.reshape(none * 3)
    count = 0
    for q in range(len(body)):
        _prefetch_query(keys, coords, normals, body, R, t, cell_m, q + _AHEAD, mode, first, none)
        px, py, pz = body[q, 0], body[q, 1], body[q, 2]
        x = R[0, 0] * px + R[0, 1] * py + R[0, 2] * pz + t[0]
        y = R[1, 0] * px + R[1, 1] * py + R[1, 2] * pz + t[1]
        z = R[2, 0] * px + R[2, 1] * py + R[2, 2] * pz + t[2]
        j = -1
        if mode == 2 and first[q] < none:
            j = _kept_match(flat, x, y, z, anchor[q], clear[q], first[q], max_dist_m)
        if j < 0:
            _, j, second = _nearest_one(keys, rows, bits, pts, flat, cell_m, rings, x, y, z, max_dist_m, hint[q], mode > 0)
            if mode > 0:  # the clearance from here
                anchor[q, 0], anchor[q, 1], anchor[q, 2] = x, y, z
                clear[q] = np.sqrt(second)
                first[q] = j if j >= 0 else none
        if j < 0:
            continue
        match[q] = j
        count += 1
        _normal_of(keys, rows, bits, pts, flat, cache, cache_reach, cache_left, cell_m, j, k, absorb, best_d, best_j,
                   found_rows, cov, line_ratio)
        n0, n1, n2 = cache[j, 0], cache[j, 1], cache[j, 2]
        r = n0 * (x - flat[j, 0]) + n1 * (y - flat[j, 1]) + n2 * (z - flat[j, 2])
        mx = n0 * R[0, 0] + n1 * R[1, 0] + n2 * R[2, 0]  # the normal in the body frame
        my = n0 * R[0, 1] + n1 * R[1, 1] + n2 * R[2, 1]
        mz = n0 * R[0, 2] + n1 * R[1, 2] + n2 * R[2, 2]
        J[0], J[1], J[2] = py * mz - pz * my, pz * mx - px * mz, px * my - py * mx
        J[3], J[4], J[5] = mx, my, mz
        w = sigma * sigma / (sigma + r * r) ** 2
        for a in range(6):
            wa = w * J[a]
            g[a] += wa * r
            for b in range(a, 6):
                H[a, b] += wa * J[b]
    for a in range(6):
        for b in range(a):
            H[a, b] = H[b, a]
    return H, g, count, match


@njit(cache=True, inline="always")
def _kept_match(flat, x, y, z, anchor, clear, j, max_dist_m):
    """j where it is still the nearest searchable point of (x, y, z) without a search, else -1: no
    other point lay within `clear` of `anchor`, so none lies within clear - |(x, y, z) - anchor| of
    (x, y, z). The margin (1 um) stays far above the round-off of the distances a search compares.
    Beyond max_dist_m a search finds nothing: a clearance kept from a registration with a larger
    threshold keeps no match there either."""
    moved = np.sqrt((x - anchor[0]) ** 2 + (y - anchor[1]) ** 2 + (z - anchor[2]) ** 2)
    d = np.sqrt((x - flat[j, 0]) ** 2 + (y - flat[j, 1]) ** 2 + (z - flat[j, 2]) ** 2)
    return j if d + moved < clear - 1e-6 and d < max_dist_m else -1


@njit(cache=True, inline="always")
def _surface_normal(A, out, line_ratio):
    """Into out (3,): the normal of the surface that points of covariance A (3, 3) sample, their
    smallest axis; where they lie on one line (middle eigenvalue below line_ratio of the largest;
    0: never) across the vertical, the axis across it nearest the vertical. Such a line is mostly a
    ring the LiDAR drew on the ground, seen from where it was drawn (the rings lie metres apart
    there): its smallest axis is set by the range noise, across the beam, tilted towards the sensor
    by the beam's depression, and the rings drawn as the sensor moves on are pulled back onto it,
    towards "no motion", most with a LiDAR pitched down, whose rings lie close and steep. The
    ground's normal is the vertical (the odometry frame is levelled, or the base's)."""
    if line_ratio > 0.0:
        lam = _eigenvalues(A)
        if lam[1] < line_ratio * lam[2]:
            u = _null_axis(A, lam[2])
            if abs(u[2]) < LINE_MAX_UZ:
                s = 1.0 / np.sqrt(1.0 - u[2] * u[2])
                out[0], out[1], out[2] = -u[2] * u[0] * s, -u[2] * u[1] * s, (1.0 - u[2] * u[2]) * s
                return
    out[:] = _smallest_axis(A)


@njit(cache=True, inline="always")
def _eigenvalues(A):
    """The eigenvalues (3,) of a symmetric (3, 3) matrix, ascending (closed form)."""
    lam = np.empty(3)
    q = (A[0, 0] + A[1, 1] + A[2, 2]) / 3.0
    p1 = A[0, 1] ** 2 + A[0, 2] ** 2 + A[1, 2] ** 2
    p2 = (A[0, 0] - q) ** 2 + (A[1, 1] - q) ** 2 + (A[2, 2] - q) ** 2 + 2.0 * p1
    if p2 <= 1e-30:
        lam[:] = q
        return lam
    p = np.sqrt(p2 / 6.0)
    r = 0.5 * ((A[0, 0] - q) * ((A[1, 1] - q) * (A[2, 2] - q) - A[1, 2] ** 2)
               - A[0, 1] * (A[0, 1] * (A[2, 2] - q) - A[1, 2] * A[0, 2])
               + A[0, 2] * (A[0, 1] * A[1, 2] - (A[1, 1] - q) * A[0, 2])) / p ** 3
    phi = np.arccos(min(1.0, max(-1.0, r))) / 3.0
    lam[2] = q + 2.0 * p * np.cos(phi)
    lam[0] = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    lam[1] = 3.0 * q - lam[0] - lam[2]
    return lam


@njit(cache=True, inline="always")
def _null_axis(A, lam):
    """Unit vector (3,) along the eigenvector of the simple eigenvalue lam of symmetric A (3, 3):
    the largest cross product of two rows of A - lam I."""
    axis = np.zeros(3)
    best = -1.0
    for a, b in ((0, 1), (0, 2), (1, 2)):
        a0, a1, a2 = A[a, 0] - lam * (a == 0), A[a, 1] - lam * (a == 1), A[a, 2] - lam * (a == 2)
        b0, b1, b2 = A[b, 0] - lam * (b == 0), A[b, 1] - lam * (b == 1), A[b, 2] - lam * (b == 2)
        c0, c1, c2 = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
        n2 = c0 * c0 + c1 * c1 + c2 * c2
        if n2 > best:
            best = n2
            axis[0], axis[1], axis[2] = c0, c1, c2
    return axis / np.sqrt(best + 1e-300)


@njit(cache=True, inline="always")
def _smallest_axis(A):
    """Unit eigenvector of the smallest eigenvalue of a symmetric (3, 3) matrix, in closed form
    (trigonometric eigenvalue, then a cross product of two rows of A - lambda I): a LAPACK call per
    point costs more than the neighbour search."""
    p1 = A[0, 1] ** 2 + A[0, 2] ** 2 + A[1, 2] ** 2
    q = (A[0, 0] + A[1, 1] + A[2, 2]) / 3.0
    p2 = (A[0, 0] - q) ** 2 + (A[1, 1] - q) ** 2 + (A[2, 2] - q) ** 2 + 2.0 * p1
    axis = np.zeros(3)
    if p2 <= 1e-30:  # isotropic or a single point: no preferred axis
        axis[2] = 1.0
        return axis
    p = np.sqrt(p2 / 6.0)
    b00, b11, b22 = (A[0, 0] - q) / p, (A[1, 1] - q) / p, (A[2, 2] - q) / p
    b01, b02, b12 = A[0, 1] / p, A[0, 2] / p, A[1, 2] / p
    r = 0.5 * (b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02))
    phi = np.arccos(min(1.0, max(-1.0, r))) / 3.0
    lam = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    M = A.copy()
    for a in range(3):
        M[a, a] -= lam
    best = -1.0
    for a, b in ((0, 1), (0, 2), (1, 2)):
        c0 = M[a, 1] * M[b, 2] - M[a, 2] * M[b, 1]
        c1 = M[a, 2] * M[b, 0] - M[a, 0] * M[b, 2]
        c2 = M[a, 0] * M[b, 1] - M[a, 1] * M[b, 0]
        n2 = c0 * c0 + c1 * c1 + c2 * c2
        if n2 > best:
            best = n2
            axis[0], axis[1], axis[2] = c0, c1, c2
    if best > 1e-24 * p2 * p2:
        return axis / np.sqrt(best)
    # Two smallest eigenvalues equal (points on a line): any axis across the line will do.
    row = M[0]
    for a in range(1, 3):
        if M[a, 0] ** 2 + M[a, 1] ** 2 + M[a, 2] ** 2 > row[0] ** 2 + row[1] ** 2 + row[2] ** 2:
            row = M[a]
    if abs(row[0]) < 0.9 * np.sqrt(row[0] ** 2 + row[1] ** 2 + row[2] ** 2):
        axis[0], axis[1], axis[2] = 0.0, row[2], -row[1]
    else:
        axis[0], axis[1], axis[2] = -row[2], 0.0, row[0]
    return axis / np.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2 + 1e-300)


class MapIndex:
    """Incremental index of map points (world frame) in cells of `cell_m` that fill as KISS-ICP's
    voxels do (`capacity` points at least sqrt(cell_m^2 / capacity) apart, first come), of which the
    first in each octant is searchable.

    A searchable point is addressed by its slot (an int); slots stay valid until `prune` (which
    moves rows into the dropped ones): hold them only within one registration.

    refresh_share : a cached normal of k neighbours is recomputed once round(refresh_share x k)
    points (at least one) have arrived within its reach; 0: at the first, so that a cached normal
    always equals the one computed afresh. One more point among k >= 10 turns a surface's normal
    by little, and most of a map's points arrive next to points already there."""

    def __init__(self, cell_m: float, capacity: int = 8, size: int = 1 << 14, rows: int = 1 << 17,
                 line_ratio: float = 0.0, refresh_share: float = 0.0):
        self.cell_m = float(cell_m)
        self.line_ratio = float(line_ratio)  # normals of points on a line: _surface_normal
        self.refresh_share = float(refresh_share)
        self.capacity = int(capacity)
        self.min_spacing_m = float(np.sqrt(cell_m * cell_m / capacity))  # KISS-ICP's map resolution
        self._min_slots = 1 << max(4, int(np.ceil(np.log2(max(size, 16)))))
        self._used = 0
        # Rows for `rows` cells from the start: pages never written cost no memory, and the rows are
        # not copied to grow below that (a 60 m map of 0.3 m cells holds ~60k; a copy cost 5-30 ms).
        self._min_rows = max(self._min_slots // 2, int(rows))
        self._set_rows(self._min_rows)
        self._keys, self._rows = _new_table(self._min_slots)
        self._bits = np.zeros(1 << (2 * _GRID_BITS), dtype=np.uint64)
        self._normals_cached = False  # until then a point published stales nothing: skip the search
        self.searchable = 0

    @property
    def none(self) -> int:
        """The slot value meaning "no point" (as cKDTree's n)."""
        return len(self._pts) * 8

    def add(self, points: np.ndarray) -> np.ndarray:
        """Add world points (N, 3) to the cells by KISS-ICP's rule; returns the (M, 3) taken ones,
        which become searchable once `publish`ed."""
        points = np.ascontiguousarray(points, dtype=np.float64)
        taken = np.zeros(len(points), dtype=np.bool_)
        done = 0
        while True:
            self._used, stop = _add(self._keys, self._rows, *self._arrays(), self._used, points[done:],
                                    self.cell_m, self.min_spacing_m, taken[done:])
            done += stop
            if done == len(points):
                return points[taken]
            # out of room: double the rows or the table and go on
            if self._used == len(self._vox):
                self._set_rows(2 * len(self._vox))
            else:
                self._rehash(np.arange(self._used), 2 * len(self._keys))

    def publish(self, points: np.ndarray) -> None:
        """Make taken points (M, 3) searchable: each that finds its octant empty."""
        self.searchable += _publish(self._keys, self._rows, self._bits, self._pts, self._nrm, self._reach, self._left,
                                    np.ascontiguousarray(points, dtype=np.float64), self.cell_m,
                                    self._normals_cached)

    def insert(self, points: np.ndarray) -> None:
        """`add` and `publish` at once."""
        self.publish(self.add(points))

    def prune(self, centre: np.ndarray, radius_m: float) -> None:
        """Keep the cells within `radius_m` of `centre`; renumbers the slots when any go."""
        used = self._used
        slots = len(self._keys)
        while slots > self._min_slots and 8 * used < slots:  # shrink a table left mostly empty
            slots //= 2
        keep = _inside(self._row_keys[:used], np.ascontiguousarray(centre, np.float64), float(radius_m), self.cell_m)
        if slots == len(self._keys) and keep.all():  # in a field block most prunes remove nothing
            return
        new_row, self._used, gone = _fill_holes(keep, *self._arrays())
        self.searchable -= gone
        self._rehash(new_row, slots)
        _occupancy(self._row_keys, self._pts, self._used, self._bits)
        rows = len(self._vox)
        while rows > self._min_rows and 4 * self._used < rows:  # what a denser stretch left mostly empty
            rows //= 2
        if rows < len(self._vox):
            self._set_rows(rows)

    def _rehash(self, new_row: np.ndarray, slots: int) -> None:
        """The key table at `slots` slots, row r now new_row[r] (-1: dropped). The keys go in in
        their slot order, so the table (and the order of `points`) is the one the same insertions
        into a table of that size make."""
        keys, rows = _new_table(slots)
        _key_table(self._keys, self._rows, new_row, keys, rows)
        self._keys, self._rows = keys, rows

    def _arrays(self) -> tuple:
        return self._row_keys, self._vox, self._pts, self._nrm, self._reach, self._left

    def _set_rows(self, rows: int) -> None:
        """Resize the per-cell arrays to `rows`, keeping the rows in use (the others are emptied when
        taken: left unwritten, the pages of a grown block cost nothing until then)."""
        fresh = (np.empty(rows, np.int64), np.empty((rows, self.capacity, 3)), np.empty((rows, 8, 3)),
                 np.empty((rows, 8, 3)), np.empty((rows, 8)), np.empty((rows, 8), np.int32))
        if self._used:
            for new, old in zip(fresh, self._arrays()):
                new[: self._used] = old[: self._used]
        self._row_keys, self._vox, self._pts, self._nrm, self._reach, self._left = fresh

    def _rows_in_slot_order(self) -> np.ndarray:
        return self._rows[self._keys != _EMPTY]

    def voxel_points(self) -> np.ndarray:
        """(M, 3) everything the cells hold (what KISS-ICP's voxel map would hold), cells in slot order."""
        flat = self._vox[self._rows_in_slot_order()].reshape(-1, 3)
        return flat[~np.isnan(flat[:, 0])]

    def voxel_points_near(self, centre_xy, radius_m: float) -> np.ndarray:
        """(M, 3) those of `voxel_points` within `radius_m` of `centre_xy` (2,) horizontally, in
        the same order: what a search near a place needs, without copying the rest of the map."""
        return _voxel_points_near(self._keys, self._rows, self._vox, self._used, float(centre_xy[0]),
                                  float(centre_xy[1]), float(radius_m))

    def points(self) -> np.ndarray:
        """(M, 3) the searchable points, cells in slot order."""
        flat = self._pts[self._rows_in_slot_order()].reshape(-1, 3)
        return flat[~np.isnan(flat[:, 0])]

    def point(self, slots: np.ndarray) -> np.ndarray:
        return self._pts.reshape(-1, 3)[slots]

    def nearest(self, queries: np.ndarray, max_dist_m: float, hint: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(M, 3) -> distances (M,) (inf beyond max_dist_m) and slots (M,) (`none` where none).

        hint : (M,) slots of likely matches (e.g. the previous iteration's): the same result, found sooner."""
        queries = np.ascontiguousarray(queries, dtype=np.float64)
        hint = np.full(len(queries), self.none, np.int64) if hint is None else np.ascontiguousarray(hint, np.int64)
        return _nearest(self._keys, self._rows, self._bits, self._pts, self.cell_m, queries, float(max_dist_m), hint)

    def normals(self, slots: np.ndarray, k: int) -> np.ndarray:
        """(K,) slots -> (K, 3) unit normals: the smallest principal axis of the k nearest stored
        points within one cell around each (fewer where fewer exist; on one line across the vertical,
        the axis across it nearest the vertical: _surface_normal), cached until a closer point arrives."""
        self._normals_cached = True
        return _normals(self._keys, self._rows, self._bits, self._pts, self._nrm, self._reach, self._left, self.cell_m,
                        np.ascontiguousarray(slots, dtype=np.int64), int(k), self._absorb(k), self.line_ratio)

    def _absorb(self, k: int) -> int:
        """The points arriving within a normal of k neighbours' reach that it absorbs before it is stale."""
        return max(1, int(round(self.refresh_share * k)))

    def plane_system(self, body: np.ndarray, T: np.ndarray, max_dist_m: float, sigma: float, k: int,
                     hint: np.ndarray | None = None, clearance: "Clearance | None" = None
                     ) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
        """The point-to-plane system of body points (N, 3) at T (4, 4) against the searchable points
        within max_dist_m (normals of k neighbours, as `normals`), robust weights of scale sigma:
        H (6, 6), g (6,) in (rotation, translation) order, the count of matched points and the
        matches (N,) (`none` where none), which as `hint` give the next iteration's search a start.
        clearance : a `Clearance` of these body points, filled by the first call given it and
        sparing later calls (same max_dist_m, the index unchanged) the searches it proves needless."""
        self._normals_cached = True
        body = np.ascontiguousarray(body, dtype=np.float64)
        hint = np.full(len(body), self.none, np.int64) if hint is None else np.ascontiguousarray(hint, np.int64)
        mode, c = 0, clearance or _NO_CLEARANCE
        if clearance is not None:
            mode = 2 if clearance.filled else 1
            clearance.filled = True
        return _plane_system(self._keys, self._rows, self._bits, self._pts, self._nrm, self._reach, self._left,
                             self.cell_m, body, np.ascontiguousarray(T[:3, :3]), np.ascontiguousarray(T[:3, 3]),
                             float(max_dist_m), float(sigma), int(k), self._absorb(k), hint, mode, c.anchor, c.clear, c.first,
                             self.line_ratio)


class Clearance:
    """Per point of one registration: where it was last searched (anchor (N, 3), world), its match
    there (first (N,)) and the distance from there within which no other searchable point lies
    (clear (N,): the second nearest's, looked for up to CLEARANCE_M beyond the match). A later search
    from a point still nearer that match than clear minus how far the point has moved would find it
    again: it is kept without the search (the later iterations move most points by millimetres)."""

    def __init__(self, n: int):
        self.anchor, self.clear, self.first = np.empty((n, 3)), np.empty(n), np.empty(n, np.int64)
        self.filled = False

    def part(self, which) -> "Clearance":
        """A copy of the points `which` (an index or slice) of this clearance."""
        out = Clearance(0)
        out.anchor, out.clear, out.first = self.anchor[which].copy(), self.clear[which].copy(), self.first[which].copy()
        out.filled = self.filled
        return out

    def put(self, which, part: "Clearance") -> None:
        """Write `part` (from `part(which)`, searched since) back."""
        self.anchor[which], self.clear[which], self.first[which] = part.anchor, part.clear, part.first


_NO_CLEARANCE = Clearance(0)


def load_kernels() -> None:
    """Load (or compile) the index's kernels once per process, on a few points: on first use each
    costs 10-30 ms of loading from numba's cache, which would otherwise fall on one scan."""
    global _kernels_loaded
    if _kernels_loaded:
        return
    points = np.array([[0.0, 0.0, 0.0], [0.1, 0.2, 0.3], [1.0, 1.0, 1.0]])
    voxel_subsample(points, 0.3)
    in_range(points, np.zeros(len(points), np.int64), 0.1, 1.0)
    column_floor(points, 0.3)
    index = MapIndex(0.3)
    index.insert(points)
    index.normals(index.nearest(points, 0.5)[1][:2], 3)
    index.voxel_points_near((0.0, 0.0), 1.0)
    clearance = Clearance(len(points))
    for _ in range(2):  # fills the clearance, then uses it
        index.plane_system(points, np.eye(4), 0.5, 0.1, 3, None, clearance)
    index.prune(np.zeros(3), 0.5)  # drops a cell: the compaction's kernels run too
    _kernels_loaded = True


_kernels_loaded = False
