"""The working grid of cleanup on fine maps, and the cell kernels that carry its decisions back.

The cleanup's metre-scale passes (tree rows, lane blobs, gap closing, leaks, the operational
boundary) are sized in metres: run over the cells of a 1-10 mm map their kernels grow with the
square of the cells per metre, and their label and distance arrays take several bytes per cell.
They decide on a working grid instead, `k` map cells to a side (at most `work_resolution_m`);
each working cell's decision is carried to the map cells under it exactly (a class change A -> B
turns its cells of class A into B, a region turns everything outside it), so a map drawn at the
working resolution and upsampled is cleaned to the upsampled clean map. The passes sized in
cells (speckle, unknown islands) and the zones' polygons stay on the map's own cells.

A working cell's class: occupied when any of its cells is, else free when any is, else unknown
(thin structure stays, so gaps and leaks are judged as on a map drawn at that resolution).
Its cells' classes are kept as bits (`OCC_BIT`, `FREE_BIT`, `UNK_BIT`), refreshed where cells change.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from datasets.records import OccupancyGrid

OCC, FREE, UNK = OccupancyGrid.OCCUPIED, OccupancyGrid.FREE, OccupancyGrid.UNKNOWN
OCC_BIT, FREE_BIT, UNK_BIT = 1, 2, 4


@njit(cache=True, nogil=True)
def trinary_cells(data):
    """(H, W) int8 0..100 / -1 -> -1 / 0 / 100 with the saver's thresholds (`cleanup.trinary`), one pass."""
    h, w = data.shape
    out = np.empty((h, w), np.int8)
    for r in range(h):
        for c in range(w):
            v = data[r, c]
            out[r, c] = 100 if 65 <= v <= 100 else (0 if 0 <= v <= 20 else -1)
    return out


@njit(cache=True, nogil=True)
def _block_bits(t, k, bits, br, bc):
    h, w = t.shape
    b = 0
    for r in range(br * k, min(br * k + k, h)):
        for c in range(bc * k, min(bc * k + k, w)):
            v = t[r, c]
            b |= 1 if 65 <= v <= 100 else (2 if 0 <= v <= 20 else 4)
        if b == 7:
            break
    bits[br, bc] = b


@njit(cache=True, nogil=True)
def refresh_bits(t, k, bits, r0, r1, c0, c1):
    """The class bits of working cells rows r0..r1, cols c0..c1 (exclusive ends) from the map's cells."""
    for br in range(r0, r1):
        for bc in range(c0, c1):
            _block_bits(t, k, bits, br, bc)


@njit(cache=True, nogil=True)
def any_in_blocks(mask, k):
    """(H, W) bool -> (ceil(H / k), ceil(W / k)) bool: any cell of each working cell set."""
    h, w = mask.shape
    out = np.zeros(((h + k - 1) // k, (w + k - 1) // k), np.bool_)
    for r in range(h):
        for c in range(w):
            if mask[r, c]:
                out[r // k, c // k] = True
    return out


@njit(cache=True, nogil=True)
def carry_changes(t, k, before, after, bits):
    """Each working cell whose class went before -> after turns its cells of class `before` into
    `after`; returns the cells changed."""
    h, w = t.shape
    changed = 0
    for br in range(before.shape[0]):
        for bc in range(before.shape[1]):
            a, b = before[br, bc], after[br, bc]
            if a == b:
                continue
            for r in range(br * k, min(br * k + k, h)):
                for c in range(bc * k, min(bc * k + k, w)):
                    if t[r, c] == a:
                        t[r, c] = b
                        changed += 1
            _block_bits(t, k, bits, br, bc)
    return changed


@njit(cache=True, nogil=True)
def fill_outside(t, k, region, value, bits):
    """Every cell of the working cells outside `region` becomes `value`; returns the cells changed."""
    h, w = t.shape
    changed = 0
    for br in range(region.shape[0]):
        for bc in range(region.shape[1]):
            if region[br, bc]:
                continue
            for r in range(br * k, min(br * k + k, h)):
                for c in range(bc * k, min(bc * k + k, w)):
                    if t[r, c] != value:
                        t[r, c] = value
                        changed += 1
            _block_bits(t, k, bits, br, bc)
    return changed


@njit(cache=True, nogil=True)
def clear_stranded_free(t, k, bits):
    """Free cells inside occupied working cells follow the free space beside them: where none of
    the 8 working cells around is free they become unknown (the leak pass judged only free
    working cells). Returns the cells changed."""
    h, w = t.shape
    bh, bw = bits.shape
    changed = 0
    for br in range(bh):
        for bc in range(bw):
            if (bits[br, bc] & 3) != 3:
                continue
            beside = False
            for dr in range(-1, 2):
                for dc in range(-1, 2):
                    rr, cc = br + dr, bc + dc
                    if 0 <= rr < bh and 0 <= cc < bw and (bits[rr, cc] & 3) == 2:
                        beside = True
            if beside:
                continue
            for r in range(br * k, min(br * k + k, h)):
                for c in range(bc * k, min(bc * k + k, w)):
                    if t[r, c] == 0:
                        t[r, c] = -1
                        changed += 1
            _block_bits(t, k, bits, br, bc)
    return changed


class WorkingGrid:
    """The working grid over `t` (H, W) int8 trinary, k cells to a side: its geometry and its
    cells' class bits, kept in step with `t` by the kernels above."""

    def __init__(self, t: np.ndarray, k: int, grid: OccupancyGrid):
        self.t, self.k = t, k
        h, w = t.shape
        self.bits = np.zeros(((h + k - 1) // k, (w + k - 1) // k), np.uint8)
        refresh_bits(t, k, self.bits, 0, self.bits.shape[0], 0, self.bits.shape[1])
        self.grid = OccupancyGrid(np.zeros((1, 1), np.int8), grid.resolution_m * k, grid.origin_xy, grid.frame)

    def classes(self) -> np.ndarray:
        """(h, w) int8 trinary of the working cells."""
        b = self.bits
        return np.where(b & OCC_BIT, OCC, np.where(b & FREE_BIT, FREE, UNK)).astype(np.int8)

    def as_grid(self, classes: np.ndarray) -> OccupancyGrid:
        return self.grid.with_data(classes)

    def may_hold(self, window: tuple[slice, slice], bit: int, max_cells: int) -> bool:
        """Whether cells `window` may hold a component of at most `max_cells` cells of class `bit`.
        Not when working cells hold more than that: such a component, off the map's edge, leaves
        a cell of another class in each working cell it reaches (a whole one would be in it)."""
        k, (h, w) = self.k, self.t.shape
        if k * k <= max_cells:
            return True
        if (window[0].stop == h and h % k) or (window[1].stop == w and w % k):
            return True  # the part-filled working cells along the map's far edges may be small
        b = self.bits[window[0].start // k:-(-window[0].stop // k), window[1].start // k:-(-window[1].stop // k)]
        return bool((((b & bit) != 0) & ((b & ~np.uint8(bit)) != 0)).any())

    def refresh_cells(self, r0: int, r1: int, c0: int, c1: int) -> None:
        """After cells rows r0..r1, cols c0..c1 changed: the working cells over them."""
        k = self.k
        refresh_bits(self.t, k, self.bits, r0 // k, -(-r1 // k), c0 // k, -(-c1 // k))


@njit(cache=True, nogil=True)
def label_extents(labels, n):
    """(n + 1,) cells, (n + 1,) smallest row and (n + 1,) smallest column of each label (np.bincount
    would cast the labels to int64, 8 bytes a cell)."""
    h, w = labels.shape
    size = np.zeros(n + 1, np.int64)
    top = np.full(n + 1, h, np.int64)
    left = np.full(n + 1, w, np.int64)
    for r in range(h):
        for c in range(w):
            lab = labels[r, c]
            if lab:
                size[lab] += 1
                if r < top[lab]:
                    top[lab] = r
                if c < left[lab]:
                    left[lab] = c
    return size, top, left


# Components of at most m cells span at most m - 1 cells: labelled in tiles grown by a halo of m,
# each is found whole in the one tile whose core holds the top-left corner of its bounding box.
TILE_CELLS = 4096


def tiles(shape: tuple[int, int], halo: int, tile: int = TILE_CELLS):
    """(core, window) slice pairs covering (H, W): cores `tile` square, windows grown by `halo`."""
    h, w = shape
    for r0 in range(0, h, tile):
        for c0 in range(0, w, tile):
            core = (slice(r0, min(r0 + tile, h)), slice(c0, min(c0 + tile, w)))
            window = (slice(max(r0 - halo, 0), min(r0 + tile + halo, h)),
                      slice(max(c0 - halo, 0), min(c0 + tile + halo, w)))
            yield core, window


def small_owned_labels(labels: np.ndarray, n: int, max_cells: int, core: tuple[slice, slice],
                       window: tuple[slice, slice]) -> np.ndarray:
    """(n + 1,) bool: the labels of a window of at most `max_cells` cells whose bounding box starts
    in its core (label 0 never)."""
    size, top, left = label_extents(labels, n)
    r0, r1 = core[0].start - window[0].start, core[0].stop - window[0].start
    c0, c1 = core[1].start - window[1].start, core[1].stop - window[1].start
    owned = (size <= max_cells) & (top >= r0) & (top < r1) & (left >= c0) & (left < c1)
    owned[0] = False
    return owned


@njit(cache=True, nogil=True)
def erase_labels(t, labels, gone):
    """Cells of the labels `gone` (n + 1,) become free, or unknown where an 8-neighbour is unknown
    (judged on the cells as they were: a blob's own cells turned unknown do not count). `labels`
    is used as scratch. Returns the cells changed."""
    h, w = t.shape
    for r in range(h):
        for c in range(w):
            lab = labels[r, c]
            if lab <= 0 or not gone[lab]:
                continue
            near = False
            for rr in range(max(r - 1, 0), min(r + 2, h)):
                for cc in range(max(c - 1, 0), min(c + 2, w)):
                    if t[rr, cc] == -1:
                        near = True
            labels[r, c] = -1 if near else -2
    changed = 0
    for r in range(h):
        for c in range(w):
            lab = labels[r, c]
            if lab < 0:
                t[r, c] = -1 if lab == -1 else 0
                changed += 1
    return changed


@njit(cache=True, nogil=True)
def label_neighbours(labels, t, wanted):
    """(n + 1,) touches_occupied, (n + 1,) touches_free: whether a cell of each `wanted` label has
    a 4-neighbour of that class."""
    h, w = labels.shape
    n1 = wanted.shape[0]
    occ, free = np.zeros(n1, np.bool_), np.zeros(n1, np.bool_)
    for r in range(h):
        for c in range(w):
            lab = labels[r, c]
            if lab == 0 or not wanted[lab]:
                continue
            for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                if 0 <= rr < h and 0 <= cc < w:
                    v = t[rr, cc]
                    if v == 100:
                        occ[lab] = True
                    elif v == 0:
                        free[lab] = True
    return occ, free


@njit(cache=True, nogil=True)
def paint_labels(t, labels, to_free, to_occupied):
    """Cells of the labels `to_free` / `to_occupied` (n + 1,) become free / occupied; returns the cells changed."""
    h, w = t.shape
    changed = 0
    for r in range(h):
        for c in range(w):
            lab = labels[r, c]
            if lab == 0:
                continue
            if to_free[lab]:
                t[r, c] = 0
                changed += 1
            elif to_occupied[lab]:
                t[r, c] = 100
                changed += 1
    return changed
