"""Map cleanup: pure passes from a grid to a grid of the same geometry, each counting its changes.

Every pass works on the trinary classes of the map_server saver (occupied >= 65, free 0..20,
else unknown) and returns a trinary (H, W) int8 array. `clean_map` runs them in order,
repeating until a round changes nothing, which makes it idempotent.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from datasets.records import OccupancyGrid
from mapping.config import CleanupConfig
from mapping.polygons import Zones, rasterize
from mapping.row_model import RowModel
from mapping.rows import detect_rows, occupied_blobs

OCC, FREE, UNK = OccupancyGrid.OCCUPIED, OccupancyGrid.FREE, OccupancyGrid.UNKNOWN
_EIGHT = np.ones((3, 3), dtype=bool)
_FOUR = ndimage.generate_binary_structure(2, 1)


def trinary(data: np.ndarray) -> np.ndarray:
    """(H, W) int8 0..100 / -1 -> -1 / 0 / 100 with the saver's thresholds."""
    data = np.asarray(data)
    out = np.full(data.shape, UNK, dtype=np.int8)
    out[(data >= 0) & (data <= 20)] = FREE
    out[(data >= 65) & (data <= 100)] = OCC
    return out


def _disk(diameter_cells: int) -> np.ndarray:
    d = max(int(diameter_cells), 1)
    c = (d - 1) / 2.0
    yy, xx = np.mgrid[:d, :d]
    return (yy - c) ** 2 + (xx - c) ** 2 <= (d / 2.0) ** 2 + 1e-9


def remove_speckle(t: np.ndarray, max_cells: int, hits: np.ndarray | None = None, protect_hits: int = 0,
                   keep: np.ndarray | None = None) -> np.ndarray:
    """Occupied 8-connected clusters of at most `max_cells` cells vanish: they become free, or
    unknown where they touch unknown cells. With hits (H, W), clusters with a cell hit
    `protect_hits` times or more stay; so do clusters with a cell in keep (H, W) bool."""
    if max_cells <= 0:
        return t
    labels, n = ndimage.label(t == OCC, structure=_EIGHT)
    if n == 0:
        return t
    sizes = np.bincount(labels.ravel())
    small = (sizes <= max_cells)
    small[0] = False
    if hits is not None:
        small &= _blob_max(hits, labels, n) < protect_hits
    if keep is not None:
        small &= np.bincount(labels[keep], minlength=n + 1) == 0
    return _erase(t, small[labels])


def _erase(t: np.ndarray, gone: np.ndarray) -> np.ndarray:
    """Cells `gone` (H, W) bool become free, or unknown where they touch unknown space."""
    near_unknown = ndimage.binary_dilation(t == UNK, structure=_EIGHT)
    out = t.copy()
    out[gone] = np.where(near_unknown[gone], UNK, FREE)
    return out


def _blob_max(values: np.ndarray, labels: np.ndarray, n: int) -> np.ndarray:
    """(n + 1,) the maximum of `values` (H, W) over each label (0 for label 0)."""
    out = np.zeros(n + 1, dtype=np.int64)
    np.maximum.at(out, labels.ravel(), values.ravel().astype(np.int64))
    out[0] = 0
    return out


def remove_lane_blobs(t: np.ndarray, grid: OccupancyGrid, model: RowModel, max_cells: int, clearance_cells: int,
                      hits: np.ndarray | None = None, protect_hits: int = 0) -> np.ndarray:
    """Small occupied blobs (at most `max_cells` across) in the lanes and headlands of an
    orchard vanish like speckle: inside the block of `model`'s rows, off every row's line, farther than
    `clearance_cells` from other structure, and (with hits (H, W)) none of their cells hit
    `protect_hits` times or more. Without rows nothing changes."""
    if not model.found or max_cells <= 0:
        return t
    labels, n = ndimage.label(t == OCC, structure=_EIGHT)
    if n == 0:
        return t
    boxes = ndimage.find_objects(labels)
    extent = np.array([max(b[0].stop - b[0].start, b[1].stop - b[1].start) for b in boxes])
    small = np.r_[False, extent <= max_cells]
    structure = (labels > 0) & ~small[labels]
    if structure.any() and clearance_cells > 0:
        far = ndimage.distance_transform_edt(~structure) > clearance_cells
        near_structure = np.r_[False, _blob_max(~far, labels, n)[1:] > 0]
    else:
        near_structure = np.zeros(n + 1, bool)
    centre_rc = np.asarray(ndimage.center_of_mass(np.ones_like(labels), labels, np.arange(1, n + 1))).reshape(-1, 2)
    centre_xy = grid.grid_to_world(centre_rc)
    lane = np.r_[False, model.in_block(centre_xy) & ~model.on_row_line(centre_xy)]
    remove = small & lane & ~near_structure
    if hits is not None:
        remove &= _blob_max(hits, labels, n) < protect_hits
    return _erase(t, remove[labels])


def fill_unknown_islands(t: np.ndarray, max_cells: int) -> np.ndarray:
    """Unknown 4-connected pockets of at most `max_cells` cells not on the map edge: enclosed by
    free cells only they become free, by occupied cells only (the unseen inside of a trunk or a
    canopy) occupied; pockets touching both stay unknown."""
    if max_cells <= 0:
        return t
    labels, n = ndimage.label(t == UNK, structure=_FOUR)
    if n == 0:
        return t
    sizes = np.bincount(labels.ravel())
    touches_occ = np.zeros(n + 1, dtype=bool)
    touches_free = np.zeros(n + 1, dtype=bool)
    touches_occ[np.unique(labels[ndimage.binary_dilation(t == OCC, structure=_FOUR)])] = True
    touches_free[np.unique(labels[ndimage.binary_dilation(t == FREE, structure=_FOUR)])] = True
    edge = np.zeros(n + 1, dtype=bool)
    edge[np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]]))] = True
    small = (sizes <= max_cells) & ~edge
    small[0] = False
    out = t.copy()
    out[(small & touches_free & ~touches_occ)[labels]] = FREE
    out[(small & touches_occ & ~touches_free)[labels]] = OCC
    return out


def _lines(length: int) -> list[np.ndarray]:
    """Line structuring elements of `length` cells: horizontal, vertical and both diagonals."""
    flat = np.ones((1, length), dtype=bool)
    return [flat, flat.T, np.eye(length, dtype=bool), np.fliplr(np.eye(length, dtype=bool))]


def close_gaps(t: np.ndarray, gap_cells: int) -> np.ndarray:
    """Closings of the occupied cells with line elements in four directions: free gaps up to
    `gap_cells` along a wall or row fill in, corners do not fatten, and nothing occupied is ever
    removed, so thin structure survives."""
    if gap_cells <= 0:
        return t
    closed = t == OCC
    for _ in range(8):  # the union of closings is not itself closed: repeat to its fixed point
        grown = closed.copy()
        for line in _lines(gap_cells + 1):
            grown |= ndimage.binary_closing(closed, structure=line, border_value=0)
        if np.array_equal(grown, closed):
            break
        closed = grown
    out = t.copy()
    out[closed & (t == FREE)] = OCC  # only free gap cells let leaks through; unknown ones stay
    return out


def seed_cells(t: np.ndarray, trajectory_rc: np.ndarray | None) -> np.ndarray:
    """(H, W) bool: the free cells the robot stood on (within 2 cells of its trajectory), or the
    largest free region when no trajectory is given."""
    free = t == FREE
    seeds = np.zeros(t.shape, dtype=bool)
    if trajectory_rc is not None and len(trajectory_rc):
        rc = np.asarray(trajectory_rc, dtype=np.int64).reshape(-1, 2)
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < t.shape[0]) & (rc[:, 1] >= 0) & (rc[:, 1] < t.shape[1])
        seeds[rc[inside, 0], rc[inside, 1]] = True
        seeds = ndimage.binary_dilation(seeds, structure=_EIGHT, iterations=2) & free
    if not seeds.any():
        labels, n = ndimage.label(free, structure=_FOUR)
        if n:
            sizes = np.bincount(labels.ravel())
            sizes[0] = 0
            seeds = labels == int(np.argmax(sizes))
    return seeds


def reachable_free(t: np.ndarray, trajectory_rc: np.ndarray | None) -> np.ndarray:
    """(H, W) bool: free cells 4-connected to the seeds."""
    labels, _ = ndimage.label(t == FREE, structure=_FOUR)
    keep = np.unique(labels[seed_cells(t, trajectory_rc)])
    keep = keep[keep > 0]
    return np.isin(labels, keep)


def remove_leaks(t: np.ndarray, width_cells: int, trajectory_rc: np.ndarray | None) -> np.ndarray:
    """Free space that leaked through gaps becomes unknown: free spurs narrower than
    `width_cells` (a morphological opening), then free regions not connected to the seeds."""
    if width_cells <= 0:
        return t
    free = t == FREE
    opened = ndimage.binary_opening(free, structure=_disk(width_cells), border_value=0)
    out = t.copy()
    out[free & ~opened] = UNK
    out[(out == FREE) & ~reachable_free(out, trajectory_rc)] = UNK
    return out


def delineate(t: np.ndarray, mode: str, outside: str, margin_cells: int,
              trajectory_rc: np.ndarray | None, keep: np.ndarray | None = None) -> np.ndarray:
    """Everything outside the operational region becomes `outside` (unknown or occupied).

    explored: the known cells; reachable: the free cells connected to the robot's trajectory;
    either grown by `margin_cells` (so the structure bounding it stays inside) with holes filled.
    keep (H, W) bool: cells that stay inside all the same (`row_tree_cells`).
    """
    region = operational_region(t, mode, margin_cells, trajectory_rc, keep)
    if region is None:
        return t
    out = t.copy()
    out[~region] = OCC if outside == "occupied" else UNK
    if outside == "occupied" and keep is not None:
        # the row trees kept beyond the region stay apart from the occupied outside: canopy pieces
        # beside them (kept in their margin) touched it and joined them to it
        band = ndimage.binary_dilation(keep, structure=_EIGHT) & ~region
        out[band] = UNK
    return out


def operational_region(t: np.ndarray, mode: str, margin_cells: int, trajectory_rc: np.ndarray | None,
                       keep: np.ndarray | None = None):
    """(H, W) bool, the region `delineate` keeps, or None where it keeps everything."""
    if mode == "none":
        return None
    core = (t != UNK) if mode == "explored" else reachable_free(t, trajectory_rc)
    if not core.any():
        return None
    region = ndimage.binary_dilation(core, structure=_EIGHT, iterations=max(margin_cells, 0)) if margin_cells else core
    if keep is not None:
        region |= keep
    return ndimage.binary_fill_holes(region)


def row_tree_cells(t: np.ndarray, grid: OccupancyGrid, model: RowModel, margin_cells: int,
                   blobs=None) -> np.ndarray | None:
    """(H, W) bool: the occupied blobs of `t` centred on `model`'s rows (trees, thin trunks, end
    posts), grown by `margin_cells`, or None without rows. The boundary keeps them:
    the sensor sees trees far beyond the free space the robot's trajectory reaches, and a row cut
    back to that free space loses its far trees (a shorter row, or none left of it)."""
    if not model.found:
        return None
    blobs = occupied_blobs(grid.with_data(t)) if blobs is None else blobs
    if not len(blobs.cells):
        return None
    trees = np.r_[False, model.on_row(blobs.centroids_xy)][blobs.labels]
    return ndimage.binary_dilation(trees, structure=_EIGHT, iterations=margin_cells) if margin_cells > 0 else trees


def row_tree_blobs(t: np.ndarray, grid: OccupancyGrid, model: RowModel, blobs=None) -> np.ndarray | None:
    """(H, W) bool: the occupied blobs of `t` that `model` took as the trees of its rows and that
    stand mostly in unknown space (at least half the cells around them), or None without rows. A
    far tree beyond the explored space, seen by a few beams, is a blob as small as speckle: the
    speckle pass keeps these (a row lost its last tree 33 m out to it). Speckle in explored space,
    on a row's line or not, is surrounded by free cells and still goes."""
    if not model.found:
        return None
    blobs = occupied_blobs(grid.with_data(t)) if blobs is None else blobs
    if not len(blobs.cells):
        return None
    tree = np.zeros(len(blobs.centroids_xy), bool)
    for row in model.rows:
        along, across = row.coordinates(blobs.centroids_xy)
        at_tree = np.abs(along[:, None] - row.trees_xy @ row.direction_xy).min(axis=1) <= 1e-6
        tree |= at_tree & (np.abs(across) <= model.across_tolerance_m)
    around = ndimage.grey_dilation(blobs.labels, footprint=_EIGHT) * (blobs.labels == 0)
    n = len(tree) + 1
    unknown_share = np.bincount(around[t == UNK], minlength=n) / np.maximum(np.bincount(around.ravel(), minlength=n), 1)
    tree &= unknown_share[1:] >= 0.5
    return np.r_[False, tree][blobs.labels]


def apply_zones(t: np.ndarray, grid: OccupancyGrid, zones: Zones | None) -> np.ndarray:
    """Keep-out polygons and everything outside the keep-in polygons become occupied."""
    if zones is None or (not zones.keep_out and not zones.keep_in):
        return t
    out = t.copy()
    if zones.keep_out:
        out[rasterize(zones.keep_out, grid)] = OCC
    if zones.keep_in:
        out[~rasterize(zones.keep_in, grid)] = OCC
    return out


PASSES = ("speckle", "lanes", "unknown_islands", "gaps", "leaks", "boundary", "zones")


def cells_per_working_cell(resolution_m: float, work_resolution_m: float) -> int:
    """k: the whole number of map cells to a working cell's side that keeps it at most `work_resolution_m`."""
    return max(1, int(math.floor(work_resolution_m / resolution_m + 1e-9)))


def clean_map(grid: OccupancyGrid, config: CleanupConfig | None = None, trajectory_xy: np.ndarray | None = None,
              zones: Zones | None = None, hits: np.ndarray | None = None,
              weak: np.ndarray | None = None) -> tuple[OccupancyGrid, dict]:
    """Clean `grid`; returns the cleaned grid (same size, resolution, origin, frame) and a report
    {passes: {name: cells changed}, rounds, before/after cell counts, rows: the row model's
    summary, site: orchard or generic}.

    trajectory_xy : (N, 2) robot positions in the map frame, or None.
    hits : (H, W) observations that hit each cell (`MapBuilder.hit_counts`), or None.
    weak : (H, W) bool, the occupied cells that rest on the grid's hit-share rule alone
    (`MapBuilder.weak_cells`): passed through far more often than hit, real but thin evidence
    (fuzzy wall fringes, things that moved). The structural passes run without them, and they
    come back where the cleaned map is free.

    A map finer than `work_resolution_m` is cleaned on a working grid (`mapping.fine_cleanup`):
    the same passes, the metre-scale ones judged on cells at most that fine.
    """
    cfg = config or CleanupConfig()
    res = grid.resolution_m
    k = cells_per_working_cell(res, cfg.work_resolution_m)
    if k > 1:  # a fine map: the metre-scale passes decide on a coarser working grid
        from mapping.fine_cleanup import clean_on_working_grid

        cleaned, report = clean_on_working_grid(grid, cfg, k, trajectory_xy, zones, hits, weak)
        return grid.with_data(cleaned), report
    traj_rc = None if trajectory_xy is None else grid.world_to_grid(np.asarray(trajectory_xy).reshape(-1, 2))
    t = trinary(grid.data)
    model = detect_rows(grid.with_data(t), cfg.rows) if cfg.orchard else RowModel((), 0.0, 0.0, 0.0)
    lane_cells = int(round(cfg.lane_blob_max_m / res))
    clearance_cells = int(round(cfg.lane_clearance_m / res))
    margin_cells = int(math.ceil(cfg.boundary_margin_m / res))
    blobs = occupied_blobs(grid.with_data(t)) if model.found else None   # the map as built's
    row_trees = row_tree_cells(t, grid, model, margin_cells, blobs)  # the rows of the map as built
    tree_blobs = row_tree_blobs(t, grid, model, blobs)
    small_passes = {
        "speckle": lambda t: remove_speckle(t, cfg.speckle_max_cells, hits, cfg.protect_hits, tree_blobs),
        "lanes": lambda t: remove_lane_blobs(t, grid, model, lane_cells, clearance_cells, hits, cfg.protect_hits),
    }
    steps = {
        **small_passes,
        "unknown_islands": lambda t: fill_unknown_islands(t, cfg.unknown_island_max_cells),
        "gaps": lambda t: close_gaps(t, int(round(cfg.gap_close_m / res))),
        "leaks": lambda t: remove_leaks(t, int(round(cfg.leak_width_m / res)), traj_rc),
        "boundary": lambda t: delineate(t, cfg.boundary, cfg.outside, margin_cells, traj_rc, row_trees),
        "zones": lambda t: apply_zones(t, grid, zones),
    }
    before = _counts(t)
    changed = dict.fromkeys(PASSES, 0)
    changed["trinary"] = int((t != grid.data).sum())
    weak = np.zeros(t.shape, bool) if weak is None else np.asarray(weak, bool) & (t == OCC)
    t = np.where(weak, FREE, t).astype(np.int8)
    rounds = 0
    for rounds in range(1, cfg.max_rounds + 1):
        start = t
        for name in PASSES:
            new = steps[name](t)
            changed[name] += int((new != t).sum())
            t = new
        if np.array_equal(start, t):
            break
    if weak.any():
        restored = weak & (t == FREE)
        t = np.where(restored, OCC, t).astype(np.int8)
        for name, step in small_passes.items():
            new = step(t)
            changed[name] += int((new != t).sum())
            t = new
        changed["weak_restored"] = int(restored.sum())
    site = "orchard" if model.found else "generic (no tree rows found: the lane rule is off)"
    return grid.with_data(t), {"passes": changed, "rounds": rounds, "before": before, "after": _counts(t),
                               "rows": model.summary(), "site": site, "row_model": model}


def uncleaned_report(grid: OccupancyGrid, reason: str) -> dict:
    """`clean_map`'s report of a map left as it is (`reason`: why): no pass ran, no rows."""
    counts = _counts(trinary(grid.data))
    none = RowModel((), 0.0, 0.0, 0.0)
    return {"passes": dict.fromkeys(PASSES, 0), "rounds": 0, "before": counts, "after": counts,
            "rows": none.summary(), "site": f"not cleaned: {reason}", "row_model": none}


def _counts(t: np.ndarray) -> dict:
    return {"occupied": int((t == OCC).sum()), "free": int((t == FREE).sum()), "unknown": int((t == UNK).sum())}
