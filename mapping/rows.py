"""Tree rows of an orchard map: straight, parallel lines of tree-sized blobs at regular spacing.

`detect_rows` works on the centres of the tree-sized occupied blobs (larger than any speckle the
cleanup removes, at most `max_tree_m` across: a trunk with the low canopy around it):
1. a Hough transform over directions: across the rows' direction the blobs bunch at the rows'
   offsets (sum of squared histogram weights), searched coarse then fine;
2. strongest bunch first, the line through it (parallel to the others) is refitted on its
   inliers (median of their offsets); the common direction is then refined on the pooled
   scatter of the rows' blobs and the rows found again. The tolerance across a row starts at
   `across_tolerance_m` and follows the measured scatter of the rows' blobs (a built map's
   trunks and canopy pieces scatter more than a drawn map's), bounded by a share of the
   distance between rows; rows and direction are found again until it settles;
3. along each line, blobs closer than `min_spacing_m` (or half the row's measured spacing, where
   the trees stand closer) merge into one tree, and the longest run of
   trees at whole multiples of one spacing makes the row (at least `min_trees`), grown at its ends
   by blobs of any size (thin trunks) at the next lattice positions; at least `min_tree_share` of
   the positions it then spans hold a tree;
4. a site is an orchard when at least `min_rows` rows of one spacing (`same_spacing_tolerance`) are found
   and they hold most (`min_on_row_share`) of the tree-sized blobs of the block they span.
On an orchard the rows are also found from every blob up to a tree's size, each counted once (the
thin trunks of close rows whose canopies merge and scatter across the lanes), and kept where they
give more rows on lines their blobs lie closer to.
A site that is not an orchard gets an empty model, and cleanup then keeps its generic rules.
The model (`RowModel`, `TreeRow`) and its files: `mapping.row_model`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from datasets.records import OccupancyGrid
from mapping.config import RowConfig
from mapping.row_model import RowModel, TreeRow


@dataclass(frozen=True)
class Blob:
    """Occupied 8-connected components of a grid. labels : (H, W) int (0: none); for blob k
    (index k - 1): centroids_xy (K, 2) metres, cells (K,), extent_m (K,) the larger bounding-box side."""

    labels: np.ndarray
    centroids_xy: np.ndarray
    cells: np.ndarray
    extent_m: np.ndarray


def occupied_blobs(grid: OccupancyGrid) -> Blob:
    labels, n = ndimage.label(grid.data >= 65, structure=np.ones((3, 3), bool))
    if n == 0:
        return Blob(labels, np.zeros((0, 2)), np.zeros(0, np.int64), np.zeros(0))
    index = np.arange(1, n + 1)
    centre_rc = np.asarray(ndimage.center_of_mass(np.ones_like(labels), labels, index)).reshape(-1, 2)
    cells = np.bincount(labels.ravel(), minlength=n + 1)[1:]
    boxes = ndimage.find_objects(labels)
    extent = np.array([max(b[0].stop - b[0].start, b[1].stop - b[1].start) for b in boxes]) * grid.resolution_m
    return Blob(labels, grid.grid_to_world(centre_rc), cells, extent)


def _direction(xy: np.ndarray, weights: np.ndarray, cfg: RowConfig, thetas: np.ndarray):
    """How much the blobs bunch across each direction `thetas` (T,): the Hough score of the
    weighted offsets, the sum of squared bin weights. -> thetas, scores (T,)."""
    normals = np.stack([-np.sin(thetas), np.cos(thetas)], axis=1)  # (T, 2)
    offsets = xy @ normals.T  # (N, T)
    bins = np.floor((offsets - offsets.min(axis=0)) / cfg.across_tolerance_m).astype(np.int64)
    width = int(bins.max()) + 2
    flat = bins + np.arange(len(thetas))[None, :] * width
    hist = np.bincount(flat.ravel(), np.repeat(weights, len(thetas)), minlength=width * len(thetas))
    hist = hist.reshape(len(thetas), width)
    hist = hist + np.roll(hist, 1, axis=1)  # a row on a bin edge counts whole
    return thetas, (hist ** 2).sum(axis=1)


def _best_direction(xy: np.ndarray, weights: np.ndarray, cfg: RowConfig) -> float:
    """Coarse Hough peak, then a tenfold finer search around it."""
    coarse = np.radians(np.arange(0.0, 180.0, cfg.direction_bin_deg))
    thetas, score = _direction(xy, weights, cfg, coarse)
    best = thetas[int(np.argmax(score))]
    fine = best + np.radians(np.linspace(-cfg.direction_bin_deg, cfg.direction_bin_deg, 21))
    thetas, score = _direction(xy, weights, cfg, fine)
    return float(thetas[int(np.argmax(score))] % math.pi)


def _merge_pieces(along: np.ndarray, weights: np.ndarray, min_gap_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Blobs closer than `min_gap_m` along the row are pieces of one tree -> positions (T,) (weighted
    means, sorted) and for each blob (N,) its tree index."""
    order = np.argsort(along)
    tree = np.zeros(len(along), np.int64)
    tree[order] = np.concatenate([[0], np.cumsum(np.diff(along[order]) > min_gap_m)])
    n = int(tree.max()) + 1
    positions = np.bincount(tree, along * weights, n) / np.bincount(tree, weights, n)
    return positions, tree


def _tree_lattice(along: np.ndarray, weights: np.ndarray, cfg: RowConfig, spacing_m: float | None = None):
    """Tree positions (T,) along a row from its blobs' along-row positions (N,), their spacing and
    the longest regular run (bool (T,)). Blobs closer than `min_spacing_m` are pieces of one tree,
    unless the trees themselves stand closer: pieces lie within half a spacing of their own tree
    (nearer it than the next), so they merge below half the measured spacing (that of the blobs
    merged at half the smallest spacing allowed; the block's `spacing_m` when given). Merging at
    `min_spacing_m` on a 1 m lattice joined neighbouring trees whose jitter brought them closer."""
    measured_m = spacing_m
    if measured_m is None:
        measured_m = _regular_run(_merge_pieces(along, weights, 0.5 * cfg.min_spacing_m)[0], cfg)[0]
        measured_m = measured_m if _spacing_in_bounds(measured_m, cfg) else math.inf
    merge_m = min(cfg.min_spacing_m, 0.5 * measured_m)
    positions, _ = _merge_pieces(along, weights, merge_m)
    spacing, run = _regular_run(positions, cfg, spacing_m)
    return positions, spacing, run


def _spacing_in_bounds(spacing: float, cfg: RowConfig) -> bool:
    """Within `min_spacing_m`..`max_spacing_m`, to within `spacing_tolerance` (a jittered lattice at
    the bound refits a little below it)."""
    tol = cfg.spacing_tolerance
    return bool((1.0 - tol) * cfg.min_spacing_m <= spacing <= (1.0 + tol) * cfg.max_spacing_m)


def _whole_spacings(gaps, spacing: float, cfg: RowConfig):
    """(multiple, fits) of gaps (array or scalar): the whole number of spacings each spans, and
    whether it is one to `max_missing_trees` + 1 of them to within `spacing_tolerance`."""
    multiple = np.round(gaps / spacing)
    fits = (multiple >= 1) & (multiple <= cfg.max_missing_trees + 1) & \
        (np.abs(gaps - multiple * spacing) <= cfg.spacing_tolerance * spacing)
    return multiple, fits


def _regular_run(positions: np.ndarray, cfg: RowConfig, spacing_m: float | None = None) -> tuple[float, np.ndarray]:
    """Spacing and the longest run (bool (T,)) of sorted tree positions whose gaps are whole
    multiples of the spacing (up to `max_missing_trees` missing in a row, blobs between skipped);
    the spacing near `spacing_m` when given (that of the block's other rows)."""
    gaps = np.diff(positions)
    if len(gaps) == 0:
        return float("nan"), np.zeros(len(positions), bool)
    # the spacing that makes most gaps whole multiples (a missing tree doubles a gap)
    divisors = np.arange(1, cfg.max_missing_trees + 2)
    candidates = (gaps[:, None] / divisors[None, :]).ravel()
    if spacing_m is not None:
        near = np.abs(candidates - spacing_m) <= cfg.same_spacing_tolerance * spacing_m
        candidates = np.append(candidates[near], spacing_m)
    candidates = candidates[(candidates >= cfg.min_spacing_m) & (candidates <= cfg.max_spacing_m)]
    if candidates.size == 0:
        return float("nan"), np.zeros(len(positions), bool)

    def score(spacing):  # fitting gaps, less a quarter per missing tree they imply
        multiple, fits = _whole_spacings(gaps, spacing, cfg)
        return fits.sum() - 0.25 * (multiple[fits] - 1).sum()

    counts = np.array([score(c) for c in candidates])
    spacing = float(candidates[int(np.argmax(counts))])
    multiple, fits = _whole_spacings(gaps, spacing, cfg)
    if fits.sum() >= 2:  # refit the spacing on the regular gaps
        spacing = float((gaps[fits]).sum() / multiple[fits].sum())
    best: list[int] = []
    for start in range(len(positions)):  # T is small (the trees of one row)
        walk = _walk(positions, start, spacing, cfg)
        if len(walk) > len(best):
            best = walk
    run = np.zeros(len(positions), bool)
    run[best] = True
    return spacing, run


def _walk(positions: np.ndarray, start: int, spacing: float, cfg: RowConfig) -> list[int]:
    """The trees reached from `start` in steps of whole spacings. A blob short of the next
    position is skipped, not the row's end: a canopy piece, or a centroid its neighbour's
    foliage pulled aside."""
    chosen, last = [start], positions[start]
    for j in range(start + 1, len(positions)):
        gap = positions[j] - last
        if _whole_spacings(gap, spacing, cfg)[1]:
            chosen.append(j)
            last = positions[j]
        elif gap >= (1.0 - cfg.spacing_tolerance) * spacing:
            break
    return chosen


def _rows_along(theta: float, xy: np.ndarray, weights: np.ndarray, all_xy: np.ndarray, cfg: RowConfig,
                across_m: float, spacing_m: float | None = None):
    """Rows parallel to `theta`, their blobs within `across_m` of the line -> (rows, the blob
    indices of each row); their trees `spacing_m` apart when given."""
    u = np.array([math.cos(theta), math.sin(theta)])
    normal = np.array([-u[1], u[0]])
    offset = xy @ normal
    groups = []
    # 2. Row candidates, strongest first: the blobs near a peak of the offsets, the line refitted
    # through their median.
    rows, taken = [], np.zeros(len(xy), bool)
    while True:
        free = ~taken
        if free.sum() < cfg.min_trees:
            break
        # each free blob's support: the weight of the free blobs within the tolerance across
        order = np.argsort(offset[free])
        sorted_offset = offset[free][order]
        cumulative = np.concatenate([[0.0], np.cumsum(weights[free][order])])
        lo = np.searchsorted(sorted_offset, sorted_offset - across_m, side="left")
        hi = np.searchsorted(sorted_offset, sorted_offset + across_m, side="right")
        seed = np.flatnonzero(free)[order[int(np.argmax(cumulative[hi] - cumulative[lo]))]]
        member = free & (np.abs(offset - offset[seed]) <= across_m)
        taken |= member
        if member.sum() < cfg.min_trees:
            if member.sum() <= 1:
                break
            continue
        # the line through them, parallel to the others (one Hough direction for the block)
        direction = u
        for _ in range(2):
            centre = float(np.median(offset[member]))  # unweighted, as the direction
            member = (free | member) & (np.abs(offset - centre) <= across_m)
        taken |= member
        if member.sum() < cfg.min_trees:
            continue
        row_normal = normal
        row_along = xy[member] @ direction
        # 3. Trees at regular spacing along it.
        positions, spacing, run = _tree_lattice(row_along, weights[member], cfg, spacing_m)
        if run.sum() < cfg.min_trees or not _spacing_in_bounds(spacing, cfg):
            continue
        on_line = np.abs(all_xy @ row_normal - centre) <= across_m
        trees_s = _extend(positions[run], spacing, all_xy[on_line] @ direction, cfg)
        first = float(trees_s[0])
        n_positions = int(round((trees_s[-1] - first) / spacing)) + 1
        # the share counts every tree at the row's positions, also the thin trunks (blobs too small
        # to find rows from) the row grew by: they bridge gaps the regular run could not cross
        if len(trees_s) < cfg.min_tree_share * n_positions:
            continue
        groups.append(np.flatnonzero(member))
        rows.append(TreeRow(point_xy=centre * row_normal, direction_xy=direction, first_s=first, spacing_m=spacing,
                            n_positions=n_positions, trees_xy=centre * row_normal + trees_s[:, None] * direction))
    return rows, groups


def _canonical(theta: float) -> float:
    """A row direction (either sense) as the one angle in [-pi/4, 3 pi/4): rows near the x axis
    point towards +x and are listed by increasing y, whichever way the estimate fell."""
    return float((theta + math.pi / 4) % math.pi - math.pi / 4)


def _common_direction(xy: np.ndarray, groups: list) -> float:
    """The direction of the major axis of the rows' pooled within-row scatter (unweighted: big
    low-canopy pieces must not tilt the rows)."""
    scatter = np.zeros((2, 2))
    for g in groups:
        d = xy[g] - xy[g].mean(axis=0)
        scatter += d.T @ d
    major = np.linalg.eigh(scatter)[1][:, -1]
    return _canonical(math.atan2(major[1], major[0]))


def _measured_across_m(theta: float, rows: list, groups: list, xy: np.ndarray, across_m: float,
                       cfg: RowConfig) -> float:
    """The across-row tolerance that the scatter of the rows' own blobs calls for: `across_sigmas`
    robust standard deviations (1.4826 MAD) of their offsets from their row's median line (lines
    closer than two tolerances are pieces of one row), at least `across_tolerance_m`, at most
    `max_across_share` of the distance between rows. Only blobs already within the tolerance
    count, so lane clutter never widens it; repeated, it grows to the rows' full scatter."""
    normal = np.array([-math.sin(theta), math.cos(theta)])
    order = np.argsort([float(r.point_xy @ normal) for r in rows])
    merged = [[order[0]]]
    for i in order[1:]:
        previous = float(rows[merged[-1][-1]].point_xy @ normal)
        if float(rows[i].point_xy @ normal) - previous <= 2.0 * across_m:
            merged[-1].append(i)
        else:
            merged.append([i])
    offset = xy @ normal
    residuals, centres = [], []
    for pieces in merged:
        members = np.unique(np.concatenate([groups[i] for i in pieces]))
        centre = float(np.median(offset[members]))
        residuals.append(offset[members] - centre)
        centres.append(centre)
    sigma_m = 1.4826 * float(np.median(np.abs(np.concatenate(residuals))))
    cap_m = cfg.max_across_share * float(np.diff(centres).min()) if len(centres) > 1 else across_m
    return float(min(max(cfg.across_sigmas * sigma_m, cfg.across_tolerance_m), max(cap_m, cfg.across_tolerance_m)))


def detect_rows(grid: OccupancyGrid, config: RowConfig | None = None, blobs: Blob | None = None) -> RowModel:
    """The tree rows of `grid` (an empty model when fewer than `min_rows` are found)."""
    cfg = config or RowConfig()
    empty = RowModel((), cfg.across_tolerance_m, cfg.tree_tolerance_m, cfg.headland_m)
    blobs = blobs or occupied_blobs(grid)
    area_m2 = blobs.cells * grid.resolution_m ** 2
    tree_like = (blobs.extent_m <= cfg.max_tree_m + 1e-9) & (area_m2 >= cfg.min_tree_area_m2 - 1e-12)
    xy, weights = blobs.centroids_xy[tree_like], np.sqrt(blobs.cells[tree_like].astype(float))
    all_xy = blobs.centroids_xy[blobs.extent_m <= cfg.max_tree_m + 1e-9]
    model = _rows_from(xy, weights, all_xy, cfg, empty)
    if not model.found:  # the tree-sized blobs decide whether the site is an orchard
        return model
    # Where the canopies of close rows (1-1.5 m apart) merge and scatter across the lanes, the
    # thin trunks are what stands on the rows' lines: the rows are also found from every blob up
    # to a tree's size, each counted once, and kept where they give more rows on lines their
    # blobs lie closer to (speckle in the lanes also lines up, but scatters across its lines).
    # On 6 rows 1.5 m apart the canopies alone gave 4 rows, on 8 rows 1 m apart 7 rows 9 deg off.
    # Small blobs line up along an office's walls too (FR079: 9 'rows'): only an orchard's rows
    # are placed so.
    from_trunks = _rows_from(all_xy, np.ones(len(all_xy)), all_xy, cfg, empty)
    if len(from_trunks.rows) > len(model.rows) and _across_scatter_m(from_trunks, all_xy) < \
            _across_scatter_m(model, all_xy):
        return from_trunks
    return model


def _tree_count(model: RowModel) -> int:
    return int(sum(len(r.trees_xy) for r in model.rows))


def _across_scatter_m(model: RowModel, xy: np.ndarray) -> float:
    """Robust standard deviation (1.4826 MAD) of the offsets of the blobs `xy` (N, 2) on the
    model's rows from their row's line (inf for no rows)."""
    residuals = []
    for row in model.rows:
        along, across = row.coordinates(xy)
        span = (along >= row.first_s - row.spacing_m) & (along <= row.first_s + row.n_positions * row.spacing_m)
        residuals.append(across[span & (np.abs(across) <= model.across_tolerance_m)])
    residuals = np.concatenate(residuals) if residuals else np.zeros(0)
    return 1.4826 * float(np.median(np.abs(residuals))) if residuals.size else math.inf


def _rows_from(xy: np.ndarray, weights: np.ndarray, all_xy: np.ndarray, cfg: RowConfig,
               empty: RowModel) -> RowModel:
    """The rows through the blob centres `xy` (N, 2) weighted by `weights` (N,)."""
    if len(xy) < cfg.min_trees * cfg.min_rows:
        return empty
    # 1. The direction of the rows: the Hough peak. A lattice of trees reads as lines both ways,
    # and the peak takes the lines holding more trees: on a block of many short rows, its columns.
    # Rows are the lines whose trees stand closer than the lines do (the lanes are wider than the
    # gaps between trees): where the peak's lines are not, the perpendicular is tried, and kept
    # where it holds nearly as many trees (5 rows 1.25 m apart of trees 1.25 m apart: 14 broken
    # columns held 63 trees, the 5 rows 96).
    theta = _canonical(_best_direction(xy, weights, cfg))
    model = _model_along(theta, xy, weights, all_xy, cfg, empty)
    if model.found and not _trees_closer_than_rows(model):
        turned = _model_along(_canonical(theta + math.pi / 2), xy, weights, all_xy, cfg, empty)
        if turned.found and _trees_closer_than_rows(turned, margin=0.1) and \
                _tree_count(turned) >= 0.9 * _tree_count(model):
            return turned
    return model


def _trees_closer_than_rows(model: RowModel, margin: float = 0.0) -> bool:
    """The rows' trees stand closer along them than the rows stand apart, by more than `margin`
    of the distance (medians; true for one row). The perpendicular replaces the Hough peak's
    lines only where it is clearly so: on a square lattice (trees 1 m apart in rows 1 m apart)
    the two read alike and the jitter picked the short columns."""
    if len(model.rows) < 2:
        return True
    u = model.rows[0].direction_xy
    offsets = np.sort([float(r.point_xy @ np.array([-u[1], u[0]])) for r in model.rows])
    distance = float(np.median(np.diff(offsets)))
    return float(np.median([r.spacing_m for r in model.rows])) < (1.0 - margin) * distance


def _model_along(theta: float, xy: np.ndarray, weights: np.ndarray, all_xy: np.ndarray, cfg: RowConfig,
                 empty: RowModel) -> RowModel:
    """The rows near the direction `theta`, refined on the rows it gives (the pooled within-row
    scatter of their blobs); `empty` when they do not make an orchard. On a built map the blobs of
    a row scatter across it more than on a drawn one (canopy pieces, pose error): the tolerance
    across the rows then follows the measured scatter, and rows and direction are found again."""
    across_m = cfg.across_tolerance_m
    for _ in range(4):
        rows, groups = _rows_along(theta, xy, weights, all_xy, cfg, across_m)
        if not groups:
            break
        theta = _common_direction(xy, groups)
        rows, groups = _rows_along(theta, xy, weights, all_xy, cfg, across_m)
        if not groups:
            break
        measured_m = _measured_across_m(theta, rows, groups, xy, across_m, cfg)
        if abs(measured_m - across_m) <= 0.05 * across_m:
            break
        across_m = measured_m
    normal = np.array([-math.sin(theta), math.cos(theta)])
    # 4. An orchard: enough rows of one spacing. A row at a fraction of the others' spacing holds
    # canopy pieces between its trees: the rows are found again at the block's spacing.
    if rows:
        reference = float(np.median([r.spacing_m for r in rows]))
        if any(abs(r.spacing_m - reference) > cfg.same_spacing_tolerance * reference for r in rows):
            rows, _ = _rows_along(theta, xy, weights, all_xy, cfg, across_m, reference)
        rows = [r for r in rows if abs(r.spacing_m - reference) <= cfg.same_spacing_tolerance * reference]
    if len(rows) < cfg.min_rows:
        return empty
    rows.sort(key=lambda r: float(r.point_xy @ normal))
    model = RowModel(tuple(rows), across_m, cfg.tree_tolerance_m, cfg.headland_m)
    # 5. In an orchard most tree-sized blobs of the block stand in its rows; lines through a few
    # pieces of furniture among many do not make one.
    inside = model.in_block(xy)
    on = model.on_row(xy) & inside
    if weights[on].sum() < cfg.min_on_row_share * weights[inside].sum():
        return empty
    return model


def _extend(trees_s: np.ndarray, spacing: float, line_s: np.ndarray, cfg: RowConfig) -> np.ndarray:
    """Trees (sorted along-row positions) grown at both ends by blobs of any size on the line at
    the next lattice positions (thin trunks too small to find rows from), across at most
    `max_missing_trees` empty positions."""
    trees = list(trees_s)
    for sign in (-1.0, 1.0):
        end, missing = (trees[0] if sign < 0 else trees[-1]), 0
        while missing <= cfg.max_missing_trees:
            target = end + sign * spacing * (missing + 1)
            near = line_s[np.abs(line_s - target) <= cfg.tree_tolerance_m]
            if near.size:
                end, missing = float(near[np.argmin(np.abs(near - target))]), 0
                trees.insert(0, end) if sign < 0 else trees.append(end)
            else:
                missing += 1
    return np.array(trees)
