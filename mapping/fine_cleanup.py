"""`clean_map` on maps finer than the working resolution (see `mapping.working_grid`).

The same passes in the same order: the metre-scale ones decide on the working grid and their
decisions are carried to the map's cells; speckle and unknown islands (sized in cells) run on the
map's cells in tiles, so no pass holds a label or distance array of the whole map; the zones are
rasterised on the map's cells. The map's cells are edited in place, one int8 array throughout.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from datasets.records import OccupancyGrid
from mapping import cleanup
from mapping.config import CleanupConfig
from mapping.polygons import Zones, rasterize
from mapping.row_model import RowModel
from mapping.rows import detect_rows
from mapping.working_grid import (
    OCC_BIT, UNK_BIT, WorkingGrid, any_in_blocks, carry_changes, clear_stranded_free, erase_labels, fill_outside,
    label_neighbours, paint_labels, small_owned_labels, tiles, trinary_cells,
)

OCC, FREE, UNK = OccupancyGrid.OCCUPIED, OccupancyGrid.FREE, OccupancyGrid.UNKNOWN


def remove_speckle_in_tiles(work: WorkingGrid, max_cells: int, protected: np.ndarray | None) -> int:
    """`cleanup.remove_speckle` on the map's cells, tile by tile; protected (H, W) bool: cells hit
    `protect_hits` times or more. Returns the cells changed."""
    if max_cells <= 0:
        return 0
    t, changed = work.t, 0
    for core, window in tiles(t.shape, max_cells):
        if not work.may_hold(window, OCC_BIT, max_cells):
            continue
        win = t[window]
        labels, n = ndimage.label(win == OCC, structure=cleanup._EIGHT)
        if n == 0:
            continue
        gone = small_owned_labels(labels, n, max_cells, core, window)
        if protected is not None and gone.any():
            gone[labels[protected[window] & (labels > 0)]] = False
        if gone.any():
            changed += erase_labels(win, labels, gone)
            work.refresh_cells(window[0].start, window[0].stop, window[1].start, window[1].stop)
    return changed


def fill_unknown_islands_in_tiles(work: WorkingGrid, max_cells: int) -> int:
    """`cleanup.fill_unknown_islands` on the map's cells, tile by tile. Returns the cells changed."""
    if max_cells <= 0:
        return 0
    t, changed = work.t, 0
    h, w = t.shape
    for core, window in tiles(t.shape, max_cells):
        if not work.may_hold(window, UNK_BIT, max_cells):
            continue
        win = t[window]
        labels, n = ndimage.label(win == UNK, structure=cleanup._FOUR)
        if n == 0:
            continue
        small = small_owned_labels(labels, n, max_cells, core, window)
        edges = [labels[i] for i, at_map_edge in ((0, window[0].start == 0), (-1, window[0].stop == h)) if at_map_edge]
        edges += [labels[:, j] for j, at_map_edge in ((0, window[1].start == 0), (-1, window[1].stop == w))
                  if at_map_edge]
        if edges:
            small[np.concatenate(edges)] = False
        if not small.any():
            continue
        touches_occ, touches_free = label_neighbours(labels, win, small)
        n_changed = paint_labels(win, labels, small & touches_free & ~touches_occ, small & touches_occ & ~touches_free)
        if n_changed:
            changed += n_changed
            work.refresh_cells(window[0].start, window[0].stop, window[1].start, window[1].stop)
    return changed


def _carried(work: WorkingGrid, decide) -> int:
    """A metre-scale pass `decide` (working classes -> working classes) carried to the map's cells."""
    before = work.classes()
    return carry_changes(work.t, work.k, before, decide(before), work.bits)


def _leaks(work: WorkingGrid, width_cells: int, trajectory_rc) -> int:
    if width_cells <= 0:
        return 0
    changed = _carried(work, lambda c: cleanup.remove_leaks(c, width_cells, trajectory_rc))
    return changed + clear_stranded_free(work.t, work.k, work.bits)


def _boundary(work: WorkingGrid, cfg: CleanupConfig, margin_cells: int, trajectory_rc, row_trees) -> int:
    region = cleanup.operational_region(work.classes(), cfg.boundary, margin_cells, trajectory_rc, row_trees)
    if region is None:
        return 0
    return fill_outside(work.t, work.k, region, np.int8(OCC if cfg.outside == "occupied" else UNK), work.bits)


def _zones(work: WorkingGrid, grid: OccupancyGrid, zones: Zones | None) -> int:
    if zones is None or (not zones.keep_out and not zones.keep_in):
        return 0
    t, changed = work.t, 0
    for polygons, inside in ((zones.keep_out, True), (zones.keep_in, False)):
        if polygons:
            mask = rasterize(polygons, grid)
            if not inside:
                np.logical_not(mask, out=mask)
            changed += int(np.count_nonzero(t[mask] != OCC))
            t[mask] = OCC
            del mask
    if changed:
        work.refresh_cells(0, t.shape[0], 0, t.shape[1])
    return changed


def clean_on_working_grid(grid: OccupancyGrid, cfg: CleanupConfig, k: int, trajectory_xy: np.ndarray | None,
                          zones: Zones | None, hits: np.ndarray | None, weak: np.ndarray | None):
    """`cleanup.clean_map` with a working grid of k x k cells -> (int8 (H, W) cleaned cells, report)."""
    t = trinary_cells(np.ascontiguousarray(grid.data))
    work = WorkingGrid(t, k, grid)
    res = work.grid.resolution_m
    traj_rc = None if trajectory_xy is None else work.grid.world_to_grid(np.asarray(trajectory_xy).reshape(-1, 2))
    protected = None if hits is None else np.asarray(hits) >= cfg.protect_hits
    protected_work = None if protected is None else any_in_blocks(protected, k).astype(np.int64)
    model = detect_rows(work.as_grid(work.classes()), cfg.rows) if cfg.orchard else RowModel((), 0.0, 0.0, 0.0)
    lane_cells, clearance_cells = int(round(cfg.lane_blob_max_m / res)), int(round(cfg.lane_clearance_m / res))
    margin_cells = int(math.ceil(cfg.boundary_margin_m / res))
    row_trees = cleanup.row_tree_cells(work.classes(), work.grid, model, margin_cells)  # the rows as built
    small_passes = {
        "speckle": lambda: remove_speckle_in_tiles(work, cfg.speckle_max_cells, protected),
        "lanes": lambda: _carried(work, lambda c: cleanup.remove_lane_blobs(
            c, work.as_grid(c), model, lane_cells, clearance_cells, protected_work, 1)),
    }
    steps = {
        **small_passes,
        "unknown_islands": lambda: fill_unknown_islands_in_tiles(work, cfg.unknown_island_max_cells),
        "gaps": lambda: _carried(work, lambda c: cleanup.close_gaps(c, int(round(cfg.gap_close_m / res)))),
        "leaks": lambda: _leaks(work, int(round(cfg.leak_width_m / res)), traj_rc),
        "boundary": lambda: _boundary(work, cfg, margin_cells, traj_rc, row_trees),
        "zones": lambda: _zones(work, grid, zones),
    }
    before = cleanup._counts(t)
    changed = dict.fromkeys(cleanup.PASSES, 0)
    changed["trinary"] = int(np.count_nonzero(t != grid.data))
    if weak is not None:
        weak = np.asarray(weak, bool) & (t == OCC)
        t[weak] = FREE
        work.refresh_cells(0, t.shape[0], 0, t.shape[1])
    rounds = 0
    for rounds in range(1, cfg.max_rounds + 1):
        round_changes = 0
        for name in cleanup.PASSES:
            n = steps[name]()
            changed[name] += n
            round_changes += n
        if round_changes == 0:
            break
    if weak is not None and weak.any():
        restored = weak & (t == FREE)
        del weak
        t[restored] = OCC
        work.refresh_cells(0, t.shape[0], 0, t.shape[1])
        for name, step in small_passes.items():
            changed[name] += step()
        changed["weak_restored"] = int(restored.sum())
    site = "orchard" if model.found else "generic (no tree rows found: the lane rule is off)"
    return t, {"passes": changed, "rounds": rounds, "before": before, "after": cleanup._counts(t),
               "rows": model.summary(), "site": site, "row_model": model, "working_resolution_m": res}
